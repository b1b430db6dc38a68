"""The declared parameters (``config/param_schema.yaml``): type, range and known keys, checked before a set is stored.

A change is refused with INVALID_PARAMETERS naming the key (``/params/step/swing_height``), what was wrong and,
for an unknown key, the nearest known ones. Keys under a plugin instance name (``<instance>/<key>``, the
plugin's own settings) and under the schema's open sections are accepted; declared ones are still checked.
"""
from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.yaml_files import read_yaml

SCHEMA_FILE = "param_schema.yaml"
_TYPES = ("number", "integer", "boolean", "string", "numbers", "integers", "strings")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_integer(v: Any) -> bool:
    return _is_number(v) and float(v).is_integer()


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:60] + "..."


@dataclass(frozen=True)
class Spec:
    """One declared parameter."""

    type: str
    min: float | None = None
    max: float | None = None
    exclusive_min: float | None = None
    items: int | None = None
    min_items: int | None = None
    enum: tuple | None = None  # the values allowed (strings: the modes of a setting)

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is not a valid value, or None."""
        if self.type in ("numbers", "integers", "strings"):
            if not isinstance(v, list):
                return f"must be a list of {self.type}, got {_show(v)}"
            if self.items is not None and len(v) != self.items:
                return f"must have {self.items} items, got {len(v)}"
            if self.min_items is not None and len(v) < self.min_items:
                return f"must have at least {self.min_items} items, got {len(v)}"
            scalar = {"numbers": "number", "integers": "integer", "strings": "string"}[self.type]
            for i, x in enumerate(v):
                p = Spec(scalar, self.min, self.max, self.exclusive_min).problem(x)
                if p:
                    return f"item {i} {p}"
            return None
        if self.type == "boolean":
            return None if isinstance(v, bool) else f"must be true or false, got {_show(v)}"
        if self.type == "string":
            if not isinstance(v, str):
                return f"must be a string, got {_show(v)}"
            return None if self.enum is None or v in self.enum else f"must be one of {', '.join(self.enum)}, got {_show(v)}"
        if self.type == "integer" and not _is_integer(v):
            return f"must be an integer, got {_show(v)}"
        if not _is_number(v):
            return f"must be a number, got {_show(v)}"
        if self.exclusive_min is not None and not v > self.exclusive_min:
            return f"must be greater than {self.exclusive_min:g}, got {v:g}"
        if self.min is not None and v < self.min:
            return f"must be at least {self.min:g}, got {v:g}"
        if self.max is not None and v > self.max:
            return f"must be at most {self.max:g}, got {v:g}"
        return None


@dataclass
class ParamSchema:
    """Declared parameters by '/'-path, plus the sections whose keys are free."""

    specs: dict[str, Spec]
    open_sections: set[str] = field(default_factory=set)

    @property
    def sections(self) -> set[str]:
        out = set()
        for k in self.specs:
            parts = k.split("/")
            out.update("/".join(parts[:i]) for i in range(1, len(parts)))
        return out

    def check(self, params: dict[str, Any], plugin_instances: Iterable[str] = ()) -> None:
        """Raise ServiceError(INVALID_PARAMETERS) for the first unknown key or bad value of ``params``."""
        free = self.open_sections | set(plugin_instances)
        sections = self.sections
        for key, value in _leaves(params):
            path = f"/params/{key}"
            spec = self.specs.get(key)
            if spec is not None:
                if isinstance(value, dict):
                    raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"{key} is a value, not a section", path)
                p = spec.problem(value)
                if p:
                    raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"{key} {p}", path)
                continue
            if key.split("/", 1)[0] in free:
                continue
            if key in sections:
                members = sorted(k for k in self.specs if k.startswith(key + "/"))[:4]
                raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"{key} is a section (e.g. {', '.join(members)}), "
                                                                 f"not a value", path)
            raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"unknown parameter {key!r}{self.did_you_mean(key)}",
                               path)

    def did_you_mean(self, key: str) -> str:
        """`` (did you mean 'a' or 'b'?)`` for the nearest known keys; empty when none is near."""
        known = list(self.specs)
        near = difflib.get_close_matches(key, known, n=3, cutoff=0.6)
        if near and difflib.SequenceMatcher(None, key, near[0]).ratio() >= 0.9:
            return f" (did you mean {near[0]!r}?)"
        last = key.rsplit("/", 1)[-1]
        near += [k for k in known if k.rsplit("/", 1)[-1] == last and k not in near]
        if not near:
            by_leaf = {k.rsplit("/", 1)[-1]: k for k in known}
            near = [by_leaf[m] for m in difflib.get_close_matches(last, list(by_leaf), n=2, cutoff=0.75)]
        if not near:
            return ""
        return " (did you mean " + " or ".join(repr(k) for k in near[:3]) + "?)"


def _leaves(d: dict[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for k, v in d.items():
        key = f"{prefix}/{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            yield from _leaves(v, key)
        else:
            yield key, v


def parse_schema(doc: dict[str, Any]) -> ParamSchema:
    """A ParamSchema from the parsed YAML; ValueError on a malformed declaration."""
    specs = {}
    for key, d in (doc.get("parameters") or {}).items():
        if not isinstance(d, dict) or d.get("type") not in _TYPES:
            raise ValueError(f"parameter {key!r}: type must be one of {', '.join(_TYPES)}")
        spec = {k: d[k] for k in ("type", "min", "max", "exclusive_min", "items", "min_items") if k in d}
        if "enum" in d:
            spec["enum"] = tuple(str(v) for v in d["enum"])
        specs[str(key).strip("/")] = Spec(**spec)
    return ParamSchema(specs, set(doc.get("open_sections") or []))


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime: float) -> ParamSchema:
    return parse_schema(read_yaml(path) or {})


def load_schema(config_root: Path | None = None) -> ParamSchema | None:
    """The declared parameters of every configuration layer (``config_root`` or the shipped one, then
    ``$FOOTSTEP_CONFIG``): a higher layer adds keys and may redeclare one; None when no layer declares any."""
    from common.pluginlib.config import config_dirs
    merged: ParamSchema | None = None
    for layer in config_dirs(config_root):
        p = Path(layer) / SCHEMA_FILE
        if not p.exists():
            continue
        one = _load(str(p), p.stat().st_mtime)
        if merged is None:
            merged = ParamSchema(dict(one.specs), set(one.open_sections))
        else:
            merged.specs.update(one.specs)
            merged.open_sections |= one.open_sections
    if merged is None and config_root is not None:
        return load_schema(None)
    return merged


def plugin_instances(config_root: Path | None = None) -> set[str]:
    """Every plugin instance name of every plugin set of a config tree (their settings are free keys)."""
    from common.pluginlib.config import raw_plugin_sets
    names: set[str] = set()
    for entries in raw_plugin_sets(config_root).values():
        names.update(str(k) for k in (entries or {}))
    return names


def validate_params(params: dict[str, Any], config_root: Path) -> None:
    """Check a set's (changed) parameters against the config tree's schema; ServiceError when one is wrong."""
    schema = load_schema(config_root)
    if schema is not None:
        schema.check(params, plugin_instances(config_root))
