"""Post-processing: the swing height a step needs to clear what lies between its footholds, and the step duration."""
from __future__ import annotations

import numpy as np

from common.model.messages import StepPlan
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, PostProcessPlugin
from services.planner.core.state import StepBatch
from services.planner.plugins.swing_clearance import ClearanceGrid, clearance_grid, required_apex


class StepDynamicsPostProcess(PostProcessPlugin):
    """Swing height = max(default, the apex that clears the swept sole's terrain by the clearance); duration.

    The clearance is the swing planner's rule (``swing_clearance``: the sole's box swept from the start foothold
    to the candidate, turning evenly, over the map with unknown cells as obstacles); steps that would need more
    than ``max_swing_height`` are rejected during the search, so the swing planner can clear every step kept. The
    swing height it reports during the search is a bound (``swing_kernel.swept_bound``); a finished plan's is the
    rule's own (``swing_kernel.sole_tops``), which the swing planner's apex then replaces.

    Compiled search: calls ``plugins/swing_kernel.swept_within`` too (one copy of the arithmetic).
    """

    lookup_name = "step_dynamics_post_process"

    def configure(self, params: ParameterSet) -> None:
        self.swing = params.get_float("step/swing_height", 0.10)
        self.duration = params.get_float("step/duration", 0.63)
        self.margin = float(self.setting(params, "clearance_margin", params.get_float("swing/clearance", 0.05)))
        self.max_swing = params.get_float("step/max_swing_height", 0.35)
        self.foot = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))

    def prepare(self, ctx: PlanningContext) -> None:
        self._grid: ClearanceGrid | None = None
        t = ctx.terrain
        if t is None or ctx.mode == "2d":
            return
        lat = ctx.lattice
        lo = (lat.ix0 * lat.cell, lat.iy0 * lat.cell)
        self._grid = clearance_grid(t, lo, (lo[0] + lat.width * lat.cell, lo[1] + lat.height * lat.cell), self.foot)
        ctx.cache["swing_clearance"] = self._grid

    def required(self, top: np.ndarray, z0: np.ndarray | float, z1: np.ndarray) -> np.ndarray:
        """Swing height over the higher foothold that clears ``top`` by the margin (at least the default)."""
        return np.maximum(self.swing, required_apex(top, z0, z1, self.margin))

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        """The swing clearance, along the segment from where the swing foot starts (with a map)."""
        return self._grid is not None

    def process_batch(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray | None:
        batch.step_duration[:] = self.duration
        if self._grid is None:
            batch.swing_height[:] = self.swing
            return None
        b = batch.before
        limit = np.maximum(b.z, batch.z) + self.max_swing - self.margin
        ok = self._grid.within(b.x, b.y, b.yaw, batch.x, batch.y, batch.yaw, limit)
        top = self._grid.swept_bound(b.x, b.y, b.yaw, batch.x, batch.y, batch.yaw)
        batch.swing_height[:] = np.minimum(self.required(top, b.z, batch.z), max(self.max_swing, self.swing))
        return ok & (self.swing <= self.max_swing)

    def process_plan(self, ctx: PlanningContext, plan: StepPlan) -> StepPlan:
        # each foot's last pose and its yaw (read once: a step's end is the next step's start)
        last = {f.leg: (f.pose, f.pose.yaw) for f in (plan.start.left, plan.start.right)} \
            if plan.start is not None else {}
        for s in plan.steps:
            s.step_duration = self.duration if s.step_duration <= 0 else s.step_duration
            before, after = last.get(s.foot.leg), s.foot.pose
            if self._grid is None:
                continue
            last[s.foot.leg] = (after, after.yaw)
            if before is not None:
                b, yaw0 = before
                top = self._grid.tops(b.x, b.y, yaw0, after.x, after.y, last[s.foot.leg][1]).max()
                s.swing_height = float(min(self.required(top, b.z, after.z), max(self.max_swing, self.swing)))
        return plan


PLUGINS = [StepDynamicsPostProcess]
