"""Where configuration lives: robot/policy parameter sets, plugin sets and service defaults, in layers.

The shipped ``config/`` is the lowest layer. Directories named by ``$FOOTSTEP_CONFIG`` (``os.pathsep``-separated)
and by ``--config-dir`` (every command has it; repeatable) are layered on top, later ones winning: a parameter
set or plugin set of the same name replaces the lower one, a file such as ``terrain/default.yaml`` is taken
from the highest layer that has it. A layer holds any of ``params/*.yaml``, ``plugin_sets/*.yaml`` and
``terrain/default.yaml``; within one layer a set name may be defined once.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from common.data_files import data_dir
from common.pluginlib.params import ParameterSet, load_parameter_file, resolve_inheritance
from common.pluginlib.plugins import PluginDatabase, PluginDescription, PluginError, parse_plugin_set
from common.pluginlib.yaml_files import read_yaml

ROLES = ("planner", "terrain", "step_control")
ENV = "FOOTSTEP_CONFIG"


def default_config_dir() -> Path:
    """The configuration shipped with the package (the repository's ``config/`` in a checkout)."""
    return data_dir("config")


def config_dirs(base: Path | None = None) -> list[Path]:
    """The configuration layers, lowest first: ``base`` (default: the shipped one), then ``$FOOTSTEP_CONFIG``."""
    layers = [Path(base) if base is not None else default_config_dir()]
    for part in os.environ.get(ENV, "").split(os.pathsep):
        if part.strip():
            layers.append(Path(part).expanduser().resolve())
    out: list[Path] = []
    for d in layers:  # a directory named twice counts where it was named last
        if d in out:
            out.remove(d)
        out.append(d)
    return out


def config_dir() -> Path:
    """The base configuration layer (the shipped ``config/``); the user layers go on top of it."""
    return default_config_dir()


def add_config_dir(path: str | os.PathLike) -> Path:
    """Put a user directory on top of the layers, for this process and the processes it starts."""
    d = Path(path).expanduser().resolve()
    if not d.is_dir():
        raise ValueError(f"--config-dir {path}: not a directory")
    current = [p for p in os.environ.get(ENV, "").split(os.pathsep) if p.strip()]
    os.environ[ENV] = os.pathsep.join([*current, str(d)])
    return d


class ConfigDirAction(argparse.Action):
    """``--config-dir DIR``: layer DIR on top as soon as the flag is parsed (so defaults resolve against it)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        try:
            d = add_config_dir(values)
        except ValueError as e:
            parser.error(str(e))
        items = list(getattr(namespace, self.dest, None) or [])
        setattr(namespace, self.dest, [*items, str(d)])


def find_file(relative: str) -> Path | None:
    """``relative`` (e.g. ``terrain/default.yaml``) from the highest layer that has it, or None."""
    for d in reversed(config_dirs()):
        if (d / relative).is_file():
            return d / relative
    return None


def _layers(root: Path | None) -> list[Path]:
    return config_dirs(root)


def raw_plugin_sets(root: Path | None = None) -> dict[str, dict[str, Any]]:
    """Every plugin set under ``<layer>/plugin_sets`` as parsed YAML, by set name (``root``: the base layer)."""
    sets: dict[str, dict[str, Any]] = {}
    for layer in _layers(root):
        own: dict[str, dict[str, Any]] = {}
        for path in sorted(layer.joinpath("plugin_sets").glob("*.yaml")):
            doc = read_yaml(path) or {}
            for name, entries in (doc.get("plugin_sets") or {}).items():
                if name in own:
                    raise PluginError(f"{path}: plugin set {name!r} is defined twice")
                own[str(name)] = entries or {}
        sets.update(own)
    return sets


def plugin_set(name: str, db: PluginDatabase, root: Path | None = None) -> list[PluginDescription]:
    """The ordered descriptions of one named plugin set; PluginError if it does not exist or resolve."""
    sets = raw_plugin_sets(root)
    if name not in sets:
        raise PluginError(f"unknown plugin set {name!r} (known: {', '.join(sorted(sets)) or 'none'})")
    return parse_plugin_set(sets[name], db, sets, name)


def parameter_sets(root: Path | None = None) -> dict[str, ParameterSet]:
    """Every parameter set under ``<layer>/params``, a higher layer replacing a same-named set (``root``: the
    base layer instead of the shipped one); ``inherit:`` may name a set of any layer."""
    sets: dict[str, ParameterSet] = {}
    for layer in _layers(root):
        own: dict[str, ParameterSet] = {}
        for path in sorted((layer / "params").rglob("*.yaml")):
            for s in load_parameter_file(path):
                if s.name in own:
                    raise ValueError(f"{path}: parameter set {s.name!r} is defined twice")
                own[s.name] = s
        sets.update(own)
    return resolve_inheritance(sets)
