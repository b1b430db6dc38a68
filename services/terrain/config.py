"""The terrain service's configuration file: its plugin sets and default parameter set, from the highest
configuration layer that ships one."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from common.pluginlib.config import default_config_dir, find_file
from common.pluginlib.params import ParameterSet

DEFAULT_CONFIG = default_config_dir() / "terrain" / "default.yaml"


def load_config(path: str | os.PathLike | None = None) -> tuple[dict[str, Any], ParameterSet]:
    """(plugin sets as parsed YAML, the default parameter set) of a terrain config file; for the shipped
    default, the ``terrain/default.yaml`` of the highest configuration layer that has one."""
    if path is None or Path(path) == DEFAULT_CONFIG:
        path = find_file("terrain/default.yaml") or DEFAULT_CONFIG
    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f) or {}
    ps = doc.get("parameter_set") or {}
    name = str(ps.get("name", "terrain_default"))
    data = {k: v for k, v in ps.items() if k != "name"}
    return dict(doc.get("plugin_sets") or {}), ParameterSet(name, data)
