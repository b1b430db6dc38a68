"""Parameter sets: named, nested, revisioned parameters with typed getters (the original's generic_params).

Keys are '/'-separated paths into the nested dict (``params.get("foot/size/x")``). Unlike the original,
an int where a float is asked for is accepted (and converted), a wrong type is a clear error, and
derived values are never written back into the set.
"""
from __future__ import annotations

import copy
import os
from collections.abc import Iterator
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

from common.pluginlib.yaml_files import read_yaml

_MISSING = object()


class ParameterError(KeyError):
    """A missing or mistyped parameter."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "parameter error"


def _split(key: str) -> list[str]:
    return [k for k in key.strip("/").split("/") if k]


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """A new dict: ``over`` merged into ``base`` recursively (``over`` wins)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


@dataclass
class ParameterSet:
    """A named nested parameter set with a revision number; ``plugin_set`` names the plugin set it uses."""

    name: str
    data: dict[str, Any] = field(default_factory=dict)
    revision: int = 0

    def get(self, key: str, default: Any = _MISSING) -> Any:
        """The value at a '/'-path; ``default`` when absent (ParameterError when absent and no default)."""
        node: Any = self.data
        for part in _split(key):
            if isinstance(node, dict) and part in node:
                node = node[part]
            else:
                if default is _MISSING:
                    raise ParameterError(f"parameter set {self.name!r} has no parameter {key!r}")
                return default
        return node

    def has(self, key: str) -> bool:
        return self.get(key, _MISSING_SENTINEL) is not _MISSING_SENTINEL

    def get_float(self, key: str, default: float | object = _MISSING) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"parameter {key!r} of set {self.name!r} must be a number, got {v!r}")
        return float(v)

    def get_int(self, key: str, default: int | object = _MISSING) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
            raise ParameterError(f"parameter {key!r} of set {self.name!r} must be an integer, got {v!r}")
        return int(v)

    def get_bool(self, key: str, default: bool | object = _MISSING) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            raise ParameterError(f"parameter {key!r} of set {self.name!r} must be true or false, got {v!r}")
        return v

    def get_str(self, key: str, default: str | object = _MISSING) -> str:
        v = self.get(key, default)
        if not isinstance(v, str):
            raise ParameterError(f"parameter {key!r} of set {self.name!r} must be a string, got {v!r}")
        return v

    def get_floats(self, key: str, default: list[float] | object = _MISSING) -> list[float]:
        v = self.get(key, default)
        if not isinstance(v, (list, tuple)) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise ParameterError(f"parameter {key!r} of set {self.name!r} must be a list of numbers, got {v!r}")
        return [float(x) for x in v]

    def subset(self, prefix: str) -> ParameterSet:
        """The parameters under ``prefix`` as their own set (empty when absent)."""
        sub = self.get(prefix, {})
        return ParameterSet(f"{self.name}/{prefix.strip('/')}", copy.deepcopy(sub) if isinstance(sub, dict) else {},
                            self.revision)

    def set(self, key: str, value: Any) -> None:
        """Set the value at a '/'-path, creating intermediate maps."""
        parts = _split(key)
        node = self.data
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value

    def merged(self, over: dict[str, Any], name: str | None = None) -> ParameterSet:
        """A copy with ``over`` merged in."""
        return ParameterSet(name or self.name, deep_merge(self.data, over), self.revision)

    @property
    def plugin_set(self) -> str:
        return str(self.data.get("plugin_set", "default"))

    def keys(self) -> Iterator[str]:
        """Every leaf key as a '/'-path."""
        def walk(node: dict[str, Any], prefix: str) -> Iterator[str]:
            for k, v in node.items():
                p = f"{prefix}/{k}" if prefix else str(k)
                if isinstance(v, dict) and v:
                    yield from walk(v, p)
                else:
                    yield p
        return walk(self.data, "")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "revision": int(self.revision), "params": copy.deepcopy(self.data)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ParameterSet:
        return cls(str(d["name"]), copy.deepcopy(dict(d.get("params", {}))), int(d.get("revision", 0)))

    def copy(self) -> ParameterSet:
        return ParameterSet(self.name, copy.deepcopy(self.data), self.revision)


_MISSING_SENTINEL = object()


T = TypeVar("T")


def setting(key: str, default: Any) -> Any:
    """A dataclass field that ``read_settings`` reads from parameter ``key``, ``default`` when the set lacks it.
    The default's type picks the getter, so a float setting's default is written ``1.0``, not ``1``."""
    return field(default=default, metadata={"param": key})


def read_settings(cls: type[T], params: ParameterSet, **given: Any) -> T:
    """Dataclass ``cls`` with every ``setting`` field read from ``params`` by the getter of its default's type
    (bool, int, float, str), and the fields in ``given`` (or not settings) as given or their defaults."""
    getters = {bool: params.get_bool, int: params.get_int, float: params.get_float, str: params.get_str}
    values = dict(given)
    for f in fields(cls):  # type: ignore[arg-type]
        key = f.metadata.get("param")
        if key is not None and f.name not in given and f.default is not MISSING:
            values[f.name] = getters[type(f.default)](key, f.default)
    return cls(**values)


class FromParams:
    """A settings dataclass that a parameter set fills: ``from_params`` reads its ``setting`` fields."""

    @classmethod
    def from_params(cls: type[T], params: ParameterSet) -> T:
        """The settings of ``params`` (the field defaults for the keys it lacks)."""
        return read_settings(cls, params)


def load_parameter_file(path: str | os.PathLike) -> list[ParameterSet]:
    """Parameter sets of one YAML file: a top-level ``parameter_sets: {name: {...}}`` map, or one set with ``name:``.

    A set may say ``inherit: other`` to start from another set of the same store.
    """
    doc = read_yaml(path) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    if "parameter_sets" in doc:
        sets = doc["parameter_sets"] or {}
        return [ParameterSet(str(n), dict(v or {})) for n, v in sets.items()]
    if "name" in doc:
        data = {k: v for k, v in doc.items() if k != "name"}
        return [ParameterSet(str(doc["name"]), data)]
    return []


def resolve_inheritance(sets: dict[str, ParameterSet]) -> dict[str, ParameterSet]:
    """Sets with ``inherit: base`` expanded (transitively); cycles and unknown bases are errors."""
    out: dict[str, ParameterSet] = {}

    def resolve(name: str, chain: tuple[str, ...]) -> ParameterSet:
        if name in out:
            return out[name]
        if name in chain:
            raise ValueError(f"parameter set inheritance cycle: {' -> '.join(chain + (name,))}")
        if name not in sets:
            raise ValueError(f"parameter set {chain[-1]!r} inherits unknown set {name!r}")
        s = sets[name]
        base = s.data.get("inherit")
        if base:
            parent = resolve(str(base), chain + (name,))
            data = deep_merge(parent.data, {k: v for k, v in s.data.items() if k != "inherit"})
            data["inherit"] = base
            res = ParameterSet(name, data, s.revision)
        else:
            res = s
        out[name] = res
        return res

    for n in sets:
        resolve(n, ())
    return out


def load_parameter_dir(directory: str | os.PathLike) -> dict[str, ParameterSet]:
    """Every parameter set in ``*.yaml`` files under ``directory`` (recursively), inheritance resolved."""
    sets: dict[str, ParameterSet] = {}
    for path in sorted(Path(directory).rglob("*.yaml")):
        for s in load_parameter_file(path):
            if s.name in sets:
                raise ValueError(f"{path}: parameter set {s.name!r} is defined twice")
            sets[s.name] = s
    return resolve_inheritance(sets)
