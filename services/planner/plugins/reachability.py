"""Reachability checks: the step polygon with yaw, height and tilt limits, and the rotate-translate-rotate policy.

The polygon rule itself lives in ``common.walking.reachability`` (step control checks plans with it too); the
plugin is a thin batch wrapper around it.
"""
from __future__ import annotations

import numpy as np

from common.pluginlib.params import ParameterSet
from common.walking.reachability import YAW_TOL, ReachabilityModel
from services.planner.core.plugin_types import PlanningContext, ReachabilityPlugin
from services.planner.core.state import StepBatch


class ReachabilityPolygon(ReachabilityPlugin):
    """The original's reachability polygon, plus the yaw range, max step height and roll/pitch limits.

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "reachability_polygon"

    def configure(self, params: ParameterSet) -> None:
        tol = self.setting(params, "tolerance", None)
        self.model = ReachabilityModel.from_params(params, None if tol is None else float(tol))
        m = self.model
        self.poly, self.yaw_lo, self.yaw_hi, self.tolerance = m.polygon, m.yaw_lo, m.yaw_hi, m.tolerance
        self.max_dz, self.max_roll, self.max_pitch = m.max_dz, m.max_roll, m.max_pitch
        self.yaw_tol = YAW_TOL
        self.raster = m.raster

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def reachable(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        return self.model.reachable(batch.dx, batch.dy, batch.dyaw, batch.dz, batch.roll, batch.pitch)


class RotateTranslateRotate(ReachabilityPlugin):
    """A policy that allows a step to rotate or to translate (forward/back or sideways), never both at once.

    Added to a set it turns omnidirectional plans into rotate-translate-rotate ones (the paper's Fig. 7).

    Compiled search: restated in ``search/fused_expand._rtr``; a change to this rule goes there too.
    """

    lookup_name = "rotate_translate_rotate"
    terrain_free = True

    def configure(self, params: ParameterSet) -> None:
        self.sep = params.get_float("foot/separation", 0.22)
        cell = params.get_float("collision_check/cell_size", 0.02)
        self.tol = float(self.setting(params, "tolerance", cell))
        self.max_rot_shift = float(self.setting(params, "max_rotation_shift", 0.05))
        self.yaw_eps = 1e-3

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def reachable(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        lateral = np.abs(batch.dy - self.sep)
        forward = np.abs(batch.dx)
        turning = np.abs(batch.dyaw) > self.yaw_eps
        translate = ~turning & ((forward <= self.tol) | (lateral <= self.tol))
        rotate = turning & (forward <= self.max_rot_shift) & (lateral <= self.tol)
        return translate | rotate


PLUGINS = [ReachabilityPolygon, RotateTranslateRotate]
