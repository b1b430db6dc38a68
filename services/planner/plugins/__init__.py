"""The default planner plugins, one module per family, and the registry the Planner loads them from."""
from __future__ import annotations

from common.pluginlib.plugins import PluginDatabase


def default_plugin_classes() -> list[type]:
    """Every default planner plugin class."""
    from services.planner.plugins import (
        body_path,
        collision,
        heuristics,
        informed_heuristic,
        post_process,
        reachability,
        state_generators,
        step_costs,
        step_plan_msg,
        swing,
        terrain_model,
    )
    mods = (state_generators, reachability, step_costs, heuristics, informed_heuristic, collision, post_process, step_plan_msg,
            terrain_model, body_path, swing)
    return [c for m in mods for c in m.PLUGINS]


def register_defaults(db: PluginDatabase) -> PluginDatabase:
    """Register the default planner plugins under their lookup names."""
    for cls in default_plugin_classes():
        db.register(cls, cls.lookup_name)
    return db
