"""The stock swing planner: a swing path that clears the swept sole's terrain by the clearance, low where it can be."""
from __future__ import annotations

import logging
import math

import numpy as np

from common.model.messages import StepPlan
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, SwingPlanner
from services.planner.core.state import FootPose
from services.planner.plugins.swing_clearance import ClearanceGrid, clearance_grid

log = logging.getLogger("footstep.planner")


def swing_profile(tops: np.ndarray, z0: float, z1: float, clearance: float,
                  max_waypoints: int = 4) -> list[tuple[float, float]]:
    """The lowest lift, plateau and set-down over ``tops`` (terrain under the sole at evenly spaced fractions of
    the swing): (fraction, sole height) of the 2 to ``max_waypoints`` (at most 4) waypoints between lift-off and
    touchdown. The foot rises straight up to ``clearance`` over what is under it, climbs only as steeply as the
    highest terrain ahead needs, crosses at the apex and comes down the same way; with fewer waypoints allowed it
    lifts (then also sets down) straight at the apex."""
    need = [t + clearance for t in np.asarray(tops, np.float64).tolist()]
    last = len(need) - 1
    za, zb = max(z0 + clearance, need[0]), max(z1 + clearance, need[-1])
    apex = max(za, zb, max(need))
    s1 = min((k / last * (apex - za) / (n - za) for k, n in enumerate(need) if n > za + 1e-6), default=0.0)
    s2 = max((1.0 - (1.0 - k / last) * (apex - zb) / (n - zb) for k, n in enumerate(need) if n > zb + 1e-6),
             default=1.0)
    pts = [(0.0, za)]
    if apex > za + 1e-3 and s1 > 1e-3:
        pts.append((s1, apex))
    if apex > zb + 1e-3 and s2 < 1.0 - 1e-3 and s2 - pts[-1][0] > 1e-3:
        pts.append((s2, apex))
    pts.append((1.0, zb))
    if len(pts) == 4 and max_waypoints == 3:
        pts = [(0.0, apex), *pts[2:]]
    elif len(pts) > max_waypoints:
        pts = [(0.0, apex), (1.0, apex)]
    return pts


class SweptSoleSwing(SwingPlanner):
    """Lift-off, 2 to 4 waypoints, touchdown: the sole's box, turned evenly from the start yaw to the end yaw and
    swept along the path, clears the map (unknown cells as obstacles) by ``swing/clearance``. The swing rises only
    where something between the footholds needs it, so on flat ground its apex is the clearance.

    Judged by ``swing_clearance`` (``swing_kernel.sole_tops``), the rule the in-search swing limit uses too
    (``StepDynamicsPostProcess``), so every step the search keeps has a swing within ``step/max_swing_height``."""

    lookup_name = "swept_sole_swing"

    def configure(self, params: ParameterSet) -> None:
        self.clearance = float(self.setting(params, "clearance", params.get_float("swing/clearance", 0.05)))
        self.max_swing = params.get_float("step/max_swing_height", 0.35)
        self.foot = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
        self.max_waypoints = int(self.setting(params, "max_waypoints", params.get_int("swing/max_waypoints", 4)))

    def _grid_for(self, ctx: PlanningContext, points: np.ndarray) -> ClearanceGrid:
        """The request's grid when the in-search limit built one for this sole, else one round ``points``."""
        g = ctx.cache.get("swing_clearance")
        lo, hi = points.min(axis=0), points.max(axis=0)
        if isinstance(g, ClearanceGrid) and g.foot == self.foot and g.covers(lo, hi):
            return g
        return clearance_grid(ctx.terrain, (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])), self.foot,
                              with_bound=False)

    def plan_swings(self, ctx: PlanningContext, plan: StepPlan, before: list[FootPose]) -> StepPlan:
        if ctx.terrain is None or ctx.mode == "2d" or not plan.steps:
            return plan
        ends = np.array([[b.x, b.y] for b in before] + [s.foot.pose.position[:2] for s in plan.steps])
        grid = self._grid_for(ctx, ends)
        for step, b in zip(plan.steps, before):
            x1, y1, z1 = step.foot.pose.position.tolist()
            qx, qy, qz, qw = step.foot.pose.orientation.tolist()
            yaw1 = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            tops = grid.tops(b.x, b.y, b.yaw, x1, y1, yaw1)
            limit = max(b.z, z1) + self.max_swing - self.clearance
            if tops.max() > limit + 1e-6:
                log.warning("step %d: no swing within %.2f m clears the terrain (it needs %.2f m)", step.index,
                            self.max_swing, tops.max() - limit + self.max_swing)
                step.valid = False
                tops = np.minimum(tops, limit)
            pts = swing_profile(tops, b.z, z1, self.clearance, self.max_waypoints)
            apex = max(z for _, z in pts) - max(b.z, z1)
            path = [[b.x, b.y, b.z]]
            path += [[b.x + (x1 - b.x) * f, b.y + (y1 - b.y) * f, z] for f, z in pts]
            path.append([x1, y1, z1])
            step.swing_path = [[float(v) for v in p] for p in path]
            step.swing_height = float(apex)
        return plan


PLUGINS = [SweptSoleSwing]
