"""Where configuration lives: robot/policy parameter sets and plugin sets under ``config/``.

``config/params/*.yaml`` hold parameter sets, ``config/plugin_sets/*.yaml`` hold plugin sets (one file per
role, set names unique across files). ``FOOTSTEP_CONFIG`` points elsewhere, e.g. at a robot team's own tree.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from common.pluginlib.params import ParameterSet, load_parameter_dir
from common.pluginlib.plugins import PluginDatabase, PluginDescription, PluginError, parse_plugin_set

ROLES = ("planner", "terrain", "step_control")


def config_dir() -> Path:
    """The configuration root (``$FOOTSTEP_CONFIG`` or the repository's ``config/``)."""
    env = os.environ.get("FOOTSTEP_CONFIG")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "config"


def raw_plugin_sets(root: Path | None = None) -> dict[str, dict[str, Any]]:
    """Every plugin set under ``<root>/plugin_sets`` as parsed YAML, by set name."""
    sets: dict[str, dict[str, Any]] = {}
    for path in sorted((root or config_dir()).joinpath("plugin_sets").glob("*.yaml")):
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f) or {}
        for name, entries in (doc.get("plugin_sets") or {}).items():
            if name in sets:
                raise PluginError(f"{path}: plugin set {name!r} is defined twice")
            sets[str(name)] = entries or {}
    return sets


def plugin_set(name: str, db: PluginDatabase, root: Path | None = None) -> list[PluginDescription]:
    """The ordered descriptions of one named plugin set; PluginError if it does not exist or resolve."""
    sets = raw_plugin_sets(root)
    if name not in sets:
        raise PluginError(f"unknown plugin set {name!r} (known: {', '.join(sorted(sets)) or 'none'})")
    return parse_plugin_set(sets[name], db, sets, name)


def parameter_sets(root: Path | None = None) -> dict[str, ParameterSet]:
    """Every parameter set under ``<root>/params``."""
    d = (root or config_dir()) / "params"
    return load_parameter_dir(d) if d.is_dir() else {}
