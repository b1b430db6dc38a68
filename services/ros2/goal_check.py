"""Whether a goal is worth starting, decided at once and without asking a service: a goal that cannot be reached
must cost the robot nothing, not the half minute a navigation waits for a map that never covers it.

``check_goal`` is the one rule, used by the goal topic and by every action: a goal (and its waypoints) with
non-finite values, beyond the terrain's coordinate limit, outside a fixed map window, or so far from the robot
that the navigation's body path cannot search the way there (the planner's ``body_path/max_cells`` over the box
round start, waypoints and goal widened by ``body_path/margin``, its OFF_MAP_LIMIT) is refused with the reason.
``GoalLimits`` holds what the rule reads from the active planner and terrain parameter sets.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from common.model.messages import Pose

#: m: the terrain takes no position farther from the origin (terrain/query, terrain/points' origin)
MAX_COORDINATE = 1e6


class Refusal(str):
    """The reason a goal is refused (a plain string), with ``kind`` for counting: non-finite, far off, off the map,
    beyond reach."""

    kind: str

    def __new__(cls, reason: str, kind: str) -> Refusal:
        out = super().__new__(cls, reason)
        out.kind = kind
        return out


@dataclass(frozen=True)
class GoalLimits:
    """What a goal is checked against; the defaults are the shipped parameter sets' values."""

    body_cell: float = 0.10           # m: body_path/cell_size
    body_margin: float = 2.0          # m: body_path/margin
    body_max_cells: int = 400_000     # body_path/max_cells
    map_x: tuple[float, float] | None = None  # terrain/map/x_range when terrain/map/mode is fixed
    map_y: tuple[float, float] | None = None

    @classmethod
    def from_params(cls, planner: Any = None, terrain: Any = None) -> GoalLimits:
        """The limits of a planner and a terrain ParameterSet (either may be None: its defaults)."""
        kw: dict[str, Any] = {}
        if planner is not None:
            kw.update(body_cell=planner.get_float("body_path/cell_size", cls.body_cell),
                      body_margin=planner.get_float("body_path/margin", cls.body_margin),
                      body_max_cells=planner.get_int("body_path/max_cells", cls.body_max_cells))
        if terrain is not None and terrain.get("terrain/map/mode", "rolling") == "fixed":
            kw.update(map_x=tuple(terrain.get_floats("terrain/map/x_range")),
                      map_y=tuple(terrain.get_floats("terrain/map/y_range")))
        limits = cls(**kw)
        if not (limits.body_cell > 0 and limits.body_margin >= 0 and limits.body_max_cells > 0):
            raise ValueError(f"body path limits must be positive: {limits}")
        return limits

    def reach_ahead(self) -> float:
        """m: the farthest goal straight along x (or y) whose body path search the planner takes."""
        width = math.ceil(2 * self.body_margin / self.body_cell)
        return max(0.0, self.body_max_cells / max(width, 1) * self.body_cell - 2 * self.body_margin)


def check_goal(goal: Pose, limits: GoalLimits, start: Pose | None = None,
               waypoints: Sequence[Pose] = ()) -> Refusal | None:
    """Why ``goal`` (through ``waypoints``, from the robot at ``start`` when known) cannot be navigated to, or None.

    World frame throughout. Without ``start`` the reach is not checked (the robot's feet are not known yet).
    """
    points = [*waypoints, goal]
    for i, p in enumerate(points):
        what = "the goal" if i == len(points) - 1 else f"waypoint {i}"
        values = [float(v) for v in p.position] + [float(v) for v in p.orientation]
        if not all(math.isfinite(v) for v in values):
            return Refusal(f"{what} has non-finite values", "non-finite")
        if max(abs(v) for v in values[:3]) > MAX_COORDINATE:
            return Refusal(f"{what} ({_xy(p)}) is more than {MAX_COORDINATE:.0e} m from the map origin: outside "
                           "any map the terrain holds", "far off")
        if limits.map_x is not None and limits.map_y is not None and not (
                limits.map_x[0] <= p.x <= limits.map_x[1] and limits.map_y[0] <= p.y <= limits.map_y[1]):
            return Refusal(f"{what} ({_xy(p)}) lies outside the fixed map, x {limits.map_x[0]:g} to "
                           f"{limits.map_x[1]:g} m, y {limits.map_y[0]:g} to {limits.map_y[1]:g} m "
                           "(terrain/map/x_range, y_range)", "off the map")
    if start is None:
        return None
    xs = [start.x, *(p.x for p in points)]
    ys = [start.y, *(p.y for p in points)]
    m, cell = limits.body_margin, limits.body_cell
    cells = math.ceil((max(xs) - min(xs) + 2 * m) / cell) * math.ceil((max(ys) - min(ys) + 2 * m) / cell)
    if cells > limits.body_max_cells:
        dist = math.hypot(goal.x - start.x, goal.y - start.y)
        return Refusal(f"the goal ({_xy(goal)}) is {dist:.1f} m from the robot, beyond the navigation's reach: "
                       f"the body path's search box round start{', waypoints' if waypoints else ''} and goal would "
                       f"hold {cells} cells of {cell:g} m, more than body_path/max_cells = {limits.body_max_cells} "
                       f"(straight ahead it reaches {limits.reach_ahead():.0f} m)", "beyond reach")
    return None


def _xy(p: Pose) -> str:
    return f"{p.x:.6g}, {p.y:.6g}"
