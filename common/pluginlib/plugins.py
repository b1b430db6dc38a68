"""Plugin library (the original's vigir_pluginlib): a class database, plugin sets from YAML, a manager.

- ``PluginDatabase`` knows plugin classes by lookup name: registered ones, Python entry points of group
  ``footstep.plugins`` and explicit ``module:Class`` imports.
- ``load_plugin_sets`` reads the original's YAML syntax (``name: none``, ``name: other``, ``{import, params}``)
  into ordered lists of ``PluginDescription``.
- ``PluginManager`` instantiates a set, looks plugins up by base class through the class hierarchy (in set
  order, not alphabetically), keeps singleton types unique, and swaps sets as a diff against what is loaded.
"""
from __future__ import annotations

import copy
import importlib
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, TypeVar

from common.pluginlib.params import ParameterSet, deep_merge
from common.pluginlib.yaml_files import read_yaml

ENTRY_POINT_GROUP = "footstep.plugins"
T = TypeVar("T", bound="Plugin")


class PluginError(ValueError):
    """A plugin that cannot be found, imported or configured."""


class Plugin:
    """Base of every plugin. Subclasses set ``singleton = True`` on a type whose instances replace each other.

    Life cycle: created once per plugin-set load with its local ``params``; ``initialize(global_params)`` then;
    ``configure(params)`` before each use with the request's parameters (cheap: read values, no heavy work
    unless they changed).
    """

    singleton: bool = False

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        self.name = name
        self.params: dict[str, Any] = copy.deepcopy(params or {})

    def param(self, key: str, default: Any = None) -> Any:
        """A local parameter by '/'-path."""
        return ParameterSet(self.name, self.params).get(key, default)

    def initialize(self, global_params: ParameterSet) -> None:
        """Called once after creation (and again when the global parameters change)."""

    def configure(self, params: ParameterSet) -> None:
        """Called with the parameters of a request before the plugin is used for it."""

    @classmethod
    def singleton_type(cls) -> type | None:
        """The most basic class in this class's hierarchy that declares ``singleton = True``."""
        found = None
        for klass in cls.__mro__:
            if isinstance(klass, type) and issubclass(klass, Plugin) and klass.__dict__.get("singleton") is True:
                found = klass
        return found

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "class": f"{type(self).__module__}:{type(self).__qualname__}",
                "types": [k.__name__ for k in type(self).__mro__ if isinstance(k, type) and issubclass(k, Plugin)],
                "params": copy.deepcopy(self.params)}


@dataclass
class PluginDescription:
    """What to instantiate: an instance name, a class (lookup name or ``module:Class``) and local params."""

    name: str
    cls: str
    params: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "class": self.cls, "params": copy.deepcopy(self.params)}


class PluginDatabase:
    """Plugin classes by lookup name."""

    def __init__(self) -> None:
        self._classes: dict[str, type[Plugin]] = {}
        self._lock = threading.Lock()

    def register(self, cls: type[Plugin], name: str | None = None) -> type[Plugin]:
        """Make ``cls`` known under ``name`` (default: its class name)."""
        if not (isinstance(cls, type) and issubclass(cls, Plugin)):
            raise PluginError(f"{cls!r} is not a Plugin class")
        with self._lock:
            self._classes[name or cls.__name__] = cls
        return cls

    def register_all(self, classes: Iterable[type[Plugin]]) -> None:
        for c in classes:
            self.register(c)

    def discover(self, group: str = ENTRY_POINT_GROUP) -> list[str]:
        """Register the plugins advertised as entry points; returns their names. Broken ones are skipped."""
        names = []
        for ep in metadata.entry_points(group=group):
            try:
                self.register(ep.load(), ep.name)
                names.append(ep.name)
            except Exception:  # a broken third-party plugin must not take the service down
                continue
        return names

    def resolve(self, ref: str) -> type[Plugin]:
        """The class for a lookup name or a ``module:Class`` path."""
        with self._lock:
            if ref in self._classes:
                return self._classes[ref]
        if ":" in ref:
            mod, _, qual = ref.partition(":")
            try:
                obj: Any = importlib.import_module(mod)
                for part in qual.split("."):
                    obj = getattr(obj, part)
            except (ImportError, AttributeError) as e:
                raise PluginError(f"cannot import plugin class {ref!r}: {e}") from None
            if not (isinstance(obj, type) and issubclass(obj, Plugin)):
                raise PluginError(f"{ref!r} is not a Plugin class")
            return obj
        raise PluginError(f"unknown plugin {ref!r} (known: {', '.join(sorted(self._classes)) or 'none'})")

    def has(self, ref: str) -> bool:
        try:
            self.resolve(ref)
            return True
        except PluginError:
            return False

    def classes(self, base: type | None = None) -> dict[str, type[Plugin]]:
        """Known classes (optionally only those that are a ``base``)."""
        with self._lock:
            return {n: c for n, c in self._classes.items() if base is None or issubclass(c, base)}


def parse_plugin_set(entries: dict[str, Any] | None, db: PluginDatabase,
                     sets: dict[str, dict[str, Any]] | None = None, set_name: str = "") -> list[PluginDescription]:
    """Ordered descriptions of one plugin set in the original's syntax.

    ``name: none`` instantiates the plugin whose lookup name is ``name``; ``name: other`` and
    ``name: {import: other, params: {...}}`` inherit from ``other`` (a plugin of this set, then of any set,
    then a lookup name or ``module:Class``), with ``params`` overriding the inherited ones.
    """
    entries = entries or {}
    sets = sets or {}
    out = []
    for name in entries:
        cls, params = _resolve_entry(name, entries, sets, db, set_name, ())
        out.append(PluginDescription(str(name), cls, params))
    return out


def _resolve_entry(name: str, entries: dict[str, Any], sets: dict[str, dict[str, Any]], db: PluginDatabase,
                   set_name: str, chain: tuple[str, ...]) -> tuple[str, dict[str, Any]]:
    if name in chain:
        raise PluginError(f"plugin set {set_name!r}: import cycle {' -> '.join(chain + (name,))}")
    spec = entries.get(name, "none")
    if spec is None or spec == "none":
        return _class_ref(name, db, set_name), {}
    if isinstance(spec, str):
        spec = {"import": spec}
    if not isinstance(spec, dict):
        raise PluginError(f"plugin set {set_name!r}: entry {name!r} must be 'none', a name or a mapping")
    unknown = set(spec) - {"import", "params", "class"}
    if unknown:
        raise PluginError(f"plugin set {set_name!r}: entry {name!r} has unknown keys {sorted(unknown)}")
    params = dict(spec.get("params") or {})
    base = spec.get("import") or spec.get("class")
    if base is None:
        return _class_ref(name, db, set_name), params
    base = str(base)
    if base == name:
        return _class_ref(base, db, set_name), params
    if base in entries:
        cls, base_params = _resolve_entry(base, entries, sets, db, set_name, chain + (name,))
        return cls, deep_merge(base_params, params)
    for other_name, other in sets.items():
        if other_name != set_name and isinstance(other, dict) and base in other:
            cls, base_params = _resolve_entry(base, other, sets, db, other_name, chain + (name,))
            return cls, deep_merge(base_params, params)
    return _class_ref(base, db, set_name), params


def _class_ref(ref: str, db: PluginDatabase, set_name: str) -> str:
    try:
        db.resolve(ref)
    except PluginError as e:
        raise PluginError(f"plugin set {set_name!r}: {e}") from None
    return ref


def load_plugin_sets(source: str | dict[str, Any], db: PluginDatabase) -> dict[str, list[PluginDescription]]:
    """Every plugin set of a YAML file (path or already parsed dict with a ``plugin_sets`` map)."""
    if isinstance(source, str):
        doc = read_yaml(source) or {}
    else:
        doc = source
    sets = doc.get("plugin_sets", doc) or {}
    return {str(n): parse_plugin_set(v, db, sets, str(n)) for n, v in sets.items()}


@dataclass
class LoadReport:
    """What a plugin-set load did, by instance name."""

    created: list[str] = field(default_factory=list)
    reconfigured: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)


class PluginManager:
    """The active plugin instances of one service, in explicit order."""

    def __init__(self, db: PluginDatabase, global_params: ParameterSet | None = None):
        self.db = db
        self.global_params = global_params or ParameterSet("empty")
        self._plugins: dict[str, Plugin] = {}
        self._descriptions: dict[str, PluginDescription] = {}
        self._lock = threading.RLock()
        self.loaded_set: str = ""

    def add(self, desc: PluginDescription) -> Plugin:
        """Instantiate and activate one plugin; a singleton type replaces its previous instance."""
        cls = self.db.resolve(desc.cls)
        plugin = self._instantiate(cls, desc)
        with self._lock:
            st = cls.singleton_type()
            if st is not None:
                for n, p in list(self._plugins.items()):
                    if n != desc.name and isinstance(p, st):
                        self._remove(n)
            self._plugins[desc.name] = plugin
            self._descriptions[desc.name] = desc
        return plugin

    def _instantiate(self, cls: type[Plugin], desc: PluginDescription) -> Plugin:
        try:
            plugin = cls(desc.name, desc.params)
            plugin.initialize(self.global_params)
        except PluginError:
            raise
        except Exception as e:
            raise PluginError(f"plugin {desc.name!r} ({desc.cls}) failed to initialise: {e}") from e
        return plugin

    def _remove(self, name: str) -> None:
        self._plugins.pop(name, None)
        self._descriptions.pop(name, None)

    def remove(self, name: str) -> bool:
        with self._lock:
            present = name in self._plugins
            self._remove(name)
            return present

    def load_set(self, descriptions: list[PluginDescription], name: str = "",
                 global_params: ParameterSet | None = None) -> LoadReport:
        """Make ``descriptions`` the active set, re-creating only what changed; all or nothing on error."""
        report = LoadReport()
        params_changed = global_params is not None and global_params.to_dict() != self.global_params.to_dict()
        gp = global_params or self.global_params
        with self._lock:
            new_plugins: dict[str, Plugin] = {}
            for desc in descriptions:
                old = self._descriptions.get(desc.name)
                cur = self._plugins.get(desc.name)
                if old is not None and cur is not None and old.cls == desc.cls and old.params == desc.params:
                    if params_changed:
                        try:
                            cur.initialize(gp)
                        except Exception as e:
                            raise PluginError(f"plugin {desc.name!r} rejected the parameters: {e}") from e
                        report.reconfigured.append(desc.name)
                    else:
                        report.kept.append(desc.name)
                    new_plugins[desc.name] = cur
                else:
                    self.global_params = gp
                    new_plugins[desc.name] = self._instantiate(self.db.resolve(desc.cls), desc)
                    report.created.append(desc.name)
            seen_singletons: dict[type, str] = {}
            for n, p in new_plugins.items():
                st = type(p).singleton_type()
                if st is not None:
                    if st in seen_singletons:
                        raise PluginError(f"plugins {seen_singletons[st]!r} and {n!r} are both a {st.__name__}, "
                                          f"of which only one may be active")
                    seen_singletons[st] = n
            report.removed = [n for n in self._plugins if n not in new_plugins]
            self._plugins = new_plugins
            self._descriptions = {d.name: d for d in descriptions}
            self.global_params = gp
            self.loaded_set = name
        return report

    def get_plugins(self, base: type[T]) -> list[T]:
        """Active plugins that are a ``base`` (through the class hierarchy), in set order."""
        with self._lock:
            return [p for p in self._plugins.values() if isinstance(p, base)]

    def get_plugin(self, base: type[T], name: str | None = None) -> T | None:
        """The first active plugin that is a ``base`` (or the one named ``name``)."""
        with self._lock:
            if name is not None:
                p = self._plugins.get(name)
                return p if isinstance(p, base) else None
            for p in self._plugins.values():
                if isinstance(p, base):
                    return p
        return None

    def names(self) -> list[str]:
        with self._lock:
            return list(self._plugins)

    def describe(self) -> list[dict[str, Any]]:
        """Introspection: the active instances, their classes, types and params."""
        with self._lock:
            return [p.describe() for p in self._plugins.values()]

    def call(self, base: type[T], fn: Callable[[T], Any]) -> list[Any]:
        return [fn(p) for p in self.get_plugins(base)]
