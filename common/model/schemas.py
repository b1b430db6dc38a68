"""Request validation against ``schemas/*.json`` (JSON Schema 2020-12), with errors that name the field."""
from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import jsonschema_rs
from jsonschema import Draft202012Validator
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

from common.data_files import data_dir
from common.model.errors import ErrorCode, ServiceError

SCHEMA_DIR = data_dir("schemas")


def schema_path(name: str) -> Path:
    return SCHEMA_DIR / f"{name}.json"


@functools.cache
def _schema_docs() -> list[tuple[str, Any]]:
    out = []
    for p in sorted(SCHEMA_DIR.glob("*.json")):
        with open(p, encoding="utf-8") as f:
            doc = json.load(f)
        out.append((p.name, doc))
        if "$id" in doc:
            out.append((doc["$id"], doc))
    return out


@functools.cache
def _registry() -> Registry:
    return Registry().with_resources([(uri, Resource.from_contents(doc, default_specification=DRAFT202012))
                                      for uri, doc in _schema_docs()])


@functools.cache
def max_items(name: str, field: str) -> int:
    """The ``maxItems`` of array ``field`` of ``schemas/<name>.json``: a client splits a longer list into requests
    of at most this many, from the schema itself rather than a copy of its number."""
    with open(schema_path(name), encoding="utf-8") as f:
        return int(json.load(f)["properties"][field]["maxItems"])


@functools.cache
def validator(name: str) -> Draft202012Validator:
    """A cached validator for ``schemas/<name>.json``."""
    with open(schema_path(name), encoding="utf-8") as f:
        schema = json.load(f)
    return Draft202012Validator(schema, registry=_registry())


@functools.cache
def fast_validator(name: str) -> Any:
    """A cached compiled (Rust) validator for ``schemas/<name>.json``: a few hundred times faster than
    ``validator``, so a 10,000-step plan is checked in milliseconds, not seconds."""
    with open(schema_path(name), encoding="utf-8") as f:
        schema = json.load(f)
    return jsonschema_rs.Draft202012Validator(schema, registry=jsonschema_rs.Registry(_schema_docs()))


#: Up to this many values in a message, a refusal names the best-matching error (jsonschema's ``best_match``,
#: which walks every error); a bigger message gets the fast validator's first error, so a huge bad payload
#: cannot cost seconds of CPU.
BEST_MATCH_MAX_NODES = 20_000


def _count_nodes(obj: Any, limit: int) -> int:
    """How many values ``obj`` holds (counting stops past ``limit``)."""
    n, stack = 0, [obj]
    while stack and n <= limit:
        o = stack.pop()
        n += 1
        if isinstance(o, dict):
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)
    return n


def _has_nonfinite(obj: Any, path: str = "") -> str | None:
    if isinstance(obj, float) and not math.isfinite(obj):
        return path or "/"
    if isinstance(obj, dict):
        for k, v in obj.items():
            p = _has_nonfinite(v, f"{path}/{k}")
            if p:
                return p
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            p = _has_nonfinite(v, f"{path}/{i}")
            if p:
                return p
    return None


def validate(name: str, obj: Any) -> None:
    """Raise ServiceError(INVALID_REQUEST) naming the first offending field if ``obj`` violates the schema.

    Non-finite numbers (NaN, inf) are refused everywhere: no message of this project may carry them.
    """
    bad = _has_nonfinite(obj)
    if bad:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"non-finite number at {bad}", bad)
    fast = fast_validator(name)
    if fast.is_valid(obj):
        return
    if _count_nodes(obj, BEST_MATCH_MAX_NODES) > BEST_MATCH_MAX_NODES:
        first = next(iter(fast.iter_errors(obj)))
        path = "/" + "/".join(str(p) for p in first.instance_path)
        keyword = first.schema_path[-1] if first.schema_path else type(first.kind).__name__
        message = first.message if len(first.message) <= 160 else f"value fails {keyword!r}: …{first.message[-80:]}"
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"{path}: {message}", path)
    err = jsonschema.exceptions.best_match(validator(name).iter_errors(obj))
    if err is not None:
        path = "/" + "/".join(str(p) for p in err.absolute_path)
        message = err.message
        if len(message) > 160:  # jsonschema quotes the offending value whole; say what failed instead
            message = f"value fails {err.validator!r}: {message[:80]}…"
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"{path}: {message}", path)
