"""Post-processing: swing height that clears what lies between two footholds, and the step duration."""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from common.model.messages import StepPlan
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, PostProcessPlugin
from services.planner.core.state import StepBatch, clamp
from services.planner.plugins import post_process_kernel


class StepDynamicsPostProcess(PostProcessPlugin):
    """Swing height = max(default, highest terrain between the footholds - higher foothold + margin); duration.

    During the search a max-filtered copy of the map is sampled along each swing (cheap and conservative);
    steps that would need more than ``max_swing_height`` are rejected. The final plan is then checked with the
    exact band maximum between each pair of footholds.

    Compiled search: calls ``plugins/post_process_kernel.band_max`` too (one copy of the arithmetic).
    """

    lookup_name = "step_dynamics_post_process"

    def configure(self, params: ParameterSet) -> None:
        self.swing = params.get_float("step/swing_height", 0.10)
        self.duration = params.get_float("step/duration", 0.63)
        self.margin = float(self.setting(params, "clearance_margin", 0.05))
        self.max_swing = params.get_float("step/max_swing_height", 0.35)
        self.width = params.get_float("foot/size/y", 0.14)

    def prepare(self, ctx: PlanningContext) -> None:
        t = ctx.terrain
        self._grid = None
        if t is None or ctx.mode == "2d":
            return
        lat = ctx.lattice
        k = max(1, int(np.ceil(self.width / t.resolution)) + 1)
        pad = k * t.resolution
        x0, y0 = lat.ix0 * lat.cell - pad, lat.iy0 * lat.cell - pad
        c0 = max(0, int((x0 - t.origin[0]) / t.resolution))
        r0 = max(0, int((y0 - t.origin[1]) / t.resolution))
        c1 = int((x0 + lat.width * lat.cell + 2 * pad - t.origin[0]) / t.resolution) + 1
        r1 = int((y0 + lat.height * lat.cell + 2 * pad - t.origin[1]) / t.resolution) + 1
        crop = t.height[r0:max(r1, r0 + 1), c0:max(c1, c0 + 1)]
        h = np.where(np.isfinite(crop), crop, -np.inf).astype(np.float32)
        self._grid = ndimage.maximum_filter(h, size=k, mode="nearest")
        self._res = t.resolution
        self._origin = (t.origin[0] + c0 * t.resolution, t.origin[1] + r0 * t.resolution)
        self._step = 0.5 * k * t.resolution

    def _band_max(self, x0: float, y0: float, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        return post_process_kernel.band_max(self._grid, self._origin[0], self._origin[1], self._res, self._step,
                                         float(x0), float(y0), np.ascontiguousarray(x1, np.float64),
                                         np.ascontiguousarray(y1, np.float64))

    def _band_max_reference(self, x0: float, y0: float, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        n = np.ceil(np.hypot(x1 - x0, y1 - y0) / self._step).astype(np.int64) + 2  # per segment
        k = np.arange(n.max(initial=2))[None, :]
        t = np.minimum(k, n[:, None] - 1) / (n[:, None] - 1)  # past a segment's own samples: its end again
        px = x0 + (x1 - x0)[:, None] * t
        py = y0 + (y1 - y0)[:, None] * t
        hh, ww = self._grid.shape
        inv = 1.0 / self._res
        c = clamp(((px - self._origin[0]) * inv).astype(np.int64), 0, ww - 1)
        r = clamp(((py - self._origin[1]) * inv).astype(np.int64), 0, hh - 1)
        return self._grid[r, c].max(axis=1)

    def required(self, top: np.ndarray, z0: np.ndarray | float, z1: np.ndarray) -> np.ndarray:
        """Swing height over the higher foothold that clears ``top`` by the margin (at least the default)."""
        need = np.where(np.isfinite(top), top - np.maximum(z0, z1) + self.margin, 0.0)
        return np.maximum(self.swing, need)

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        """The swing clearance, along the segment from where the swing foot starts (with a map)."""
        return self._grid is not None

    def process_batch(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray | None:
        batch.step_duration[:] = self.duration
        if self._grid is None:
            batch.swing_height[:] = self.swing
            return None
        b = batch.before
        batch.swing_height[:] = self.required(self._band_max(b.x, b.y, batch.x, batch.y), b.z, batch.z)
        return batch.swing_height <= self.max_swing

    def process_plan(self, ctx: PlanningContext, plan: StepPlan) -> StepPlan:
        if self._grid is None or not plan.steps:
            return plan
        p0 = np.array([s.data["_before"] for s in plan.steps])
        p1 = np.array([s.foot.pose.position for s in plan.steps])
        top = ctx.terrain.max_height_along_segment(p0, p1, self.width)
        need = self.required(top, p0[:, 2], p1[:, 2])
        for s, n in zip(plan.steps, need):
            s.swing_height = float(max(s.swing_height, n))
            s.step_duration = self.duration if s.step_duration <= 0 else s.step_duration
        return plan


PLUGINS = [StepDynamicsPostProcess]
