"""State generators: candidate swing-foot placements from a stance, as arrays."""
from __future__ import annotations

import math

import numpy as np

from common.pluginlib.params import ParameterSet
from common.terrain.terrain_map import points_in_polygon
from common.walking.reachability import step_polygon, yaw_limits
from services.planner.core.plugin_types import PlanningContext, StateGeneratorPlugin
from services.planner.core.state import LEFT, FootPose


def primitives(poly: np.ndarray, yaw_range: tuple[float, float], spacing: float, bin_size: float) -> np.ndarray:
    """(K, 3) (dx, dy, dyaw) steps: a grid of ``spacing`` inside the polygon plus its vertices, times the yaw bins."""
    x0, y0 = poly.min(axis=0)
    x1, y1 = poly.max(axis=0)
    gx = np.arange(math.floor(x0 / spacing), math.ceil(x1 / spacing) + 1) * spacing
    gy = np.arange(math.floor(y0 / spacing), math.ceil(y1 / spacing) + 1) * spacing
    px, py = (a.ravel() for a in np.meshgrid(gx, gy, indexing="ij"))
    shrunk = poly + 1e-6 * np.sign(poly.mean(axis=0) - poly)
    inside = points_in_polygon(px, py, poly) | points_in_polygon(px, py, shrunk)
    pts = np.unique(np.round(np.vstack([np.column_stack([px[inside], py[inside]]), poly]), 6), axis=0)
    b0 = math.ceil(yaw_range[0] / bin_size - 1e-9)
    b1 = math.floor(yaw_range[1] / bin_size + 1e-9)
    yaws = np.arange(b0, b1 + 1) * bin_size
    xy = np.repeat(pts, len(yaws), axis=0)
    return np.column_stack([xy, np.tile(yaws, len(pts))])


class ReachabilityStateGenerator(StateGeneratorPlugin):
    """Every step of the reachability polygon sampled at ``step_range/sampling``, for every allowed yaw bin.

    Compiled search: restated in ``search/fused_expand.candidate_cells``; a change to this rule goes there too.
    """

    lookup_name = "reachability_state_generator"

    def configure(self, params: ParameterSet) -> None:
        self._params = params

    def prepare(self, ctx: PlanningContext) -> None:
        p = ctx.params
        spacing = float(self.setting(p, "sampling", p.get_float("step_range/sampling", 0.04)))
        self.spacing = spacing
        key = (tuple(map(tuple, step_polygon(p))), yaw_limits(p), spacing, ctx.lattice.bin_size)
        if getattr(self, "_key", None) != key:
            self._key = key
            self._prims = primitives(step_polygon(p), yaw_limits(p), spacing, ctx.lattice.bin_size)

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def generate(self, ctx: PlanningContext, stance: FootPose, before: FootPose,
                 leg: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sign = 1.0 if leg == LEFT else -1.0
        dx, dy, dyaw = self._prims[:, 0], sign * self._prims[:, 1], sign * self._prims[:, 2]
        c, s = math.cos(stance.yaw), math.sin(stance.yaw)
        return stance.x + c * dx - s * dy, stance.y + s * dx + c * dy, stance.yaw + dyaw


PLUGINS = [ReachabilityStateGenerator]
