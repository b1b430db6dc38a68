"""The decode guard: how every queryable and subscriber turns untrusted bytes into a request object.

One place decides what a client may send: the payload's size is checked before it is copied or decoded,
nesting depth is limited, non-finite numbers and integers outside 64 bits are refused, and every mistake
becomes ``INVALID_REQUEST`` naming where it is, with no more than ``MAX_ECHO`` characters of the input in
the message. Bugs in our own code stay ``INTERNAL``; that mapping lives in the service base.
"""
from __future__ import annotations

import math
from typing import Any

from common.model import codec
from common.model.errors import ErrorCode, ServiceError

#: The deepest nesting of lists and maps a message may have (the deepest real message nests about 8).
MAX_DEPTH = 32
#: Characters of client input an error message may quote.
MAX_ECHO = 200
_INT_LIMIT = 2 ** 63


def shorten(text: str, limit: int = MAX_ECHO) -> str:
    """``text`` cut to ``limit`` characters, saying how much was cut."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text) - limit} more characters)"


def check_size(size: int, limit: int, key: str) -> None:
    """INVALID_REQUEST when a payload of ``size`` bytes exceeds ``key``'s limit."""
    if size > limit:
        raise ServiceError(ErrorCode.INVALID_REQUEST,
                           f"payload of {size} bytes exceeds the limit of {limit} bytes for {key}")


def check_structure(obj: Any, max_depth: int = MAX_DEPTH) -> None:
    """INVALID_REQUEST, with the path, for nesting deeper than ``max_depth``, NaN/inf, or integers beyond 64 bits.

    Iterative, so a hostile document cannot exhaust the interpreter's stack.
    """
    stack: list[tuple[Any, str, int]] = [(obj, "", 0)]
    while stack:
        value, path, depth = stack.pop()
        if isinstance(value, dict):
            if depth >= max_depth:
                raise ServiceError(ErrorCode.INVALID_REQUEST,
                                   f"message nests deeper than {max_depth} levels at {shorten(path or '/')}",
                                   shorten(path or "/"))
            for k, v in value.items():
                stack.append((v, f"{path}/{shorten(str(k), 40)}", depth + 1))
        elif isinstance(value, list):
            if depth >= max_depth:
                raise ServiceError(ErrorCode.INVALID_REQUEST,
                                   f"message nests deeper than {max_depth} levels at {shorten(path or '/')}",
                                   shorten(path or "/"))
            for i, v in enumerate(value):
                stack.append((v, f"{path}/{i}", depth + 1))
        elif isinstance(value, float) and not math.isfinite(value):
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"non-finite number at {path or '/'}", path or "/")
        elif isinstance(value, int) and not isinstance(value, bool) and not -_INT_LIMIT <= value < _INT_LIMIT:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"integer out of range at {path or '/'}", path or "/")


def payload_size(payload: Any) -> int:
    """Bytes in a Zenoh payload (``ZBytes`` knows its length without copying) or a bytes-like object."""
    return 0 if payload is None else len(payload)


def decode_payload(payload: Any, encoding: str | None, *, limit: int, key: str) -> tuple[Any, str]:
    """(object, format) of an untrusted payload, or ServiceError(INVALID_REQUEST) saying what is wrong.

    ``payload`` is a ``zenoh.ZBytes`` or bytes; its size is checked against ``limit`` before it is copied.
    """
    check_size(payload_size(payload), limit, key)
    data = payload if isinstance(payload, (bytes, bytearray, memoryview)) else payload.to_bytes()
    try:
        obj, fmt = codec.decode(data, encoding)
    except RecursionError:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"message nests deeper than {MAX_DEPTH} levels") from None
    except codec.DecodeError as e:
        raise ServiceError(ErrorCode.INVALID_REQUEST, shorten(str(e))) from None
    check_structure(obj)
    return obj, fmt
