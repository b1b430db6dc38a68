"""The gateway's goal gate: ``goal_check.check_goal`` with the limits of the active planner and terrain parameter
sets (followed as they change), and the refusals counted by kind with the last reason, for ``ros2/status``."""
from __future__ import annotations

import logging
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import yaml

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib import config
from common.pluginlib.params import ParameterSet, deep_merge
from services.ros2.goal_check import GoalLimits, check_goal

log = logging.getLogger("footstep.ros2")


def terrain_defaults() -> dict[str, Any]:
    """The terrain service's own defaults (``terrain/default.yaml``), which its active set is merged over."""
    path = config.find_file("terrain/default.yaml")
    if path is None:
        return {}
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    return dict(doc.get("parameter_set") or {})


class GoalGate:
    """Checks every goal before it costs a plan; ``svc`` is the gateway's Service (for the parameter sets)."""

    def __init__(self, svc: Any = None):
        self.limits = GoalLimits()
        self._planner: ParameterSet | None = None
        self._terrain: ParameterSet | None = None
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.last: str | None = None
        if svc is not None:
            svc.on_param_set("planner", self._on_planner, report=False)
            svc.on_param_set("terrain", self._on_terrain, report=False)

    def _on_planner(self, ps: ParameterSet) -> None:
        self._planner = ps
        self._update()

    def _on_terrain(self, ps: ParameterSet) -> None:
        self._terrain = ParameterSet(ps.name, deep_merge(terrain_defaults(), ps.data), ps.revision)
        self._update()

    def _update(self) -> None:
        try:
            self.limits = GoalLimits.from_params(self._planner, self._terrain)
        except (ValueError, TypeError, KeyError) as e:  # a set the services refuse too: keep the last good limits
            log.warning("ros2: goal limits of the active parameter sets not taken: %s", e)

    def check(self, request: StepPlanRequest, feet: Feet | None) -> str | None:
        """Why ``request`` should not be planned (counted), or None; from ``feet`` unless it names its start."""
        goal = request.goal if isinstance(request.goal, Pose) else request.goal.center()
        start = request.start if request.start is not None else feet
        why = check_goal(goal, self.limits, start.center() if start is not None else None, request.waypoints)
        if why is not None:
            self.refused(why, why.kind)
        return why

    def refused(self, reason: str, kind: str) -> None:
        """Count a goal refused before planning (also those the translation refused: frame, malformed)."""
        with self._lock:
            self.counts[kind] += 1
            self.last = reason
        log.warning("ros2: goal refused (%s): %s", kind, reason)

    def status(self) -> dict[str, Any]:
        with self._lock:
            return {"counts": dict(self.counts), "last": self.last,
                    "reach_ahead_m": round(self.limits.reach_ahead(), 1),
                    "fixed_map": [self.limits.map_x, self.limits.map_y] if self.limits.map_x else None}
