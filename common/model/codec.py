"""Payload codec: msgpack (default) and JSON, with numpy arrays as ``{dtype, shape, data}``.

Decoding picks the format from the Zenoh encoding string when there is one and otherwise sniffs the
first byte (JSON documents start with ``{``, ``[`` or whitespace; msgpack maps never do).
"""
from __future__ import annotations

import base64
import json
import math
from typing import Any

import msgpack
import numpy as np

MSGPACK = "msgpack"
JSON = "json"
ENCODING_MSGPACK = "application/msgpack"
ENCODING_JSON = "application/json"

_ALLOWED_DTYPES = {"bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
                   "float16", "float32", "float64"}


class DecodeError(ValueError):
    """A payload that is not valid msgpack/JSON or not a well-formed array."""


def pack_array(a: np.ndarray) -> dict[str, Any]:
    """A numpy array as a plain dict; the data is the array's own buffer when it is contiguous."""
    a = np.asarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    data = memoryview(a).cast("B") if a.size else b""
    return {"dtype": a.dtype.name, "shape": list(a.shape), "data": data}


def unpack_array(d: Any, dtype: str | None = None, ndim: int | None = None, shape: tuple | None = None,
                 name: str = "array") -> np.ndarray:
    """The array held by a ``{dtype, shape, data}`` dict (read-only view of the payload where possible).

    ``dtype``/``ndim``/``shape`` (None entries in shape are free) are checked and a clear ValueError names the
    problem, so a service can reply with it.
    """
    if isinstance(d, np.ndarray):
        a = d
    else:
        if not isinstance(d, dict) or not {"dtype", "shape", "data"} <= set(d):
            raise ValueError(f"{name} must be an object with dtype, shape and data")
        dt = str(d["dtype"])
        if dt not in _ALLOWED_DTYPES:
            raise ValueError(f"{name}: unsupported dtype {dt!r}")
        shp = d["shape"]
        if not isinstance(shp, (list, tuple)) or not all(isinstance(s, int) and s >= 0 for s in shp):
            raise ValueError(f"{name}: shape must be a list of non-negative integers")
        data = d["data"]
        if isinstance(data, str):
            data = base64.b64decode(data)
        n = math.prod(shp) * np.dtype(dt).itemsize
        if len(data) != n:
            raise ValueError(f"{name}: data has {len(data)} bytes, dtype {dt} and shape {list(shp)} need {n}")
        a = np.frombuffer(data, dtype=dt).reshape(shp)
    if dtype is not None and a.dtype != np.dtype(dtype):
        raise ValueError(f"{name}: dtype must be {dtype}, got {a.dtype.name}")
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {list(a.shape)}")
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, a.shape))):
        raise ValueError(f"{name}: expected shape {list(shape)}, got {list(a.shape)}")
    return a


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return pack_array(o)
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, memoryview):
        return o.tobytes()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(f"cannot encode {type(o).__name__}")


def _json_default(o: Any) -> Any:
    if isinstance(o, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(o)).decode("ascii")
    return _default(o)


def _json_safe(o: Any) -> Any:
    """Replace non-finite floats with None: JSON has no NaN."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_safe(v) for v in o]
    return o


def encode(obj: Any, fmt: str = MSGPACK) -> bytes:
    """Serialise ``obj`` (dicts, lists, numbers, strings, bytes, numpy arrays, data classes) as msgpack or JSON."""
    if fmt == JSON:
        return json.dumps(_json_safe(_to_plain(obj)), default=_json_default, separators=(",", ":")).encode()
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def _to_plain(obj: Any) -> Any:
    if hasattr(obj, "to_dict") and not isinstance(obj, dict):
        return obj.to_dict()
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        d = pack_array(obj)
        d["data"] = base64.b64encode(bytes(d["data"])).decode("ascii")
        return d
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def sniff_format(payload: bytes | bytearray | memoryview, encoding: str | None = None) -> str:
    """``json`` or ``msgpack``, from the Zenoh encoding if it says, otherwise from the first byte."""
    if encoding:
        enc = encoding.lower()
        if "json" in enc or enc.startswith("text/"):
            return JSON
        if "msgpack" in enc:
            return MSGPACK
    b = bytes(payload[:1])
    return JSON if b and b in b'{["0123456789-tfn \t\r\n' else MSGPACK


def decode(payload: bytes | bytearray | memoryview, encoding: str | None = None) -> tuple[Any, str]:
    """(object, format) of a payload; raises DecodeError with the parser's reason on malformed input."""
    fmt = sniff_format(payload, encoding)
    try:
        if fmt == JSON:
            return json.loads(bytes(payload)), JSON
        return msgpack.unpackb(payload, raw=False, strict_map_key=False), MSGPACK
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, UnicodeDecodeError) as e:
        raise DecodeError(f"malformed {fmt} payload: {e}") from None
    except TypeError as e:  # a msgpack map keyed by an array or a map: valid msgpack, no Python dict holds it
        raise DecodeError(f"malformed {fmt} payload: a map key must be a string or a number ({e})") from None


def zenoh_encoding(fmt: str) -> str:
    """The Zenoh encoding string for a format."""
    return ENCODING_JSON if fmt == JSON else ENCODING_MSGPACK
