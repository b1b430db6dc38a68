"""Configuration YAML parsed once per file content (with libyaml where installed), so a request that names a
parameter set does not re-parse every file of the store: reading a small file costs microseconds, parsing it
with the pure-Python loader tens of milliseconds."""
from __future__ import annotations

import copy
import os
import threading
from typing import Any

import yaml

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_CACHE: dict[str, tuple[bytes, Any]] = {}
_LOCK = threading.Lock()
_MAX_FILES = 512


def parse_yaml(text: str | bytes) -> Any:
    """One YAML document parsed with the safe loader (libyaml's when installed)."""
    return yaml.load(text, Loader=_LOADER)


def read_yaml(path: str | os.PathLike) -> Any:
    """The parsed document of ``path`` (a fresh copy the caller may change); parsed again when its bytes changed."""
    key = os.path.realpath(path)
    with open(key, "rb") as f:
        raw = f.read()
    with _LOCK:
        hit = _CACHE.get(key)
    if hit is None or hit[0] != raw:
        hit = (raw, parse_yaml(raw.decode("utf-8")))
        with _LOCK:
            if len(_CACHE) >= _MAX_FILES:
                _CACHE.clear()
            _CACHE[key] = hit
    return copy.deepcopy(hit[1])
