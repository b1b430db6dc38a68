"""Request validation against ``schemas/*.json`` (JSON Schema 2020-12), with errors that name the field."""
from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
from jsonschema import Draft202012Validator
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

from common.data_files import data_dir
from common.model.errors import ErrorCode, ServiceError

SCHEMA_DIR = data_dir("schemas")


def schema_path(name: str) -> Path:
    return SCHEMA_DIR / f"{name}.json"


@functools.cache
def _registry() -> Registry:
    resources = []
    for p in sorted(SCHEMA_DIR.glob("*.json")):
        with open(p, encoding="utf-8") as f:
            doc = json.load(f)
        res = Resource.from_contents(doc, default_specification=DRAFT202012)
        resources.append((p.name, res))
        if "$id" in doc:
            resources.append((doc["$id"], res))
    return Registry().with_resources(resources)


@functools.cache
def validator(name: str) -> Draft202012Validator:
    """A cached validator for ``schemas/<name>.json``."""
    with open(schema_path(name), encoding="utf-8") as f:
        schema = json.load(f)
    return Draft202012Validator(schema, registry=_registry())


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
    v = validator(name)
    err = jsonschema.exceptions.best_match(v.iter_errors(obj))
    if err is not None:
        path = "/" + "/".join(str(p) for p in err.absolute_path)
        message = err.message
        if len(message) > 160:  # jsonschema quotes the offending value whole; say what failed instead
            message = f"value fails {err.validator!r}: {message[:80]}…"
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"{path}: {message}", path)
