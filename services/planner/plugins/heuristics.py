"""Heuristics of the original: the euclidean distance and the step-cost estimate."""
from __future__ import annotations

import numpy as np

from common.model.geometry import wrap_angle
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import HeuristicPlugin


class EuclideanHeuristic(HeuristicPlugin):
    """3D distance to the goal foot of the same leg, times ``weight``."""

    lookup_name = "euclidean_heuristic"

    def configure(self, params: ParameterSet) -> None:
        self.weight = float(self.setting(params, "weight", 1.0))

    def estimate(self, ctx, leg, x, y, z, yaw, stance=None):
        g = ctx.goal_foot(leg)
        return self.weight * np.sqrt((x - g.x) ** 2 + (y - g.y) ** 2 + (z - g.z) ** 2)


class StepCostHeuristic(HeuristicPlugin):
    """The original's estimate: step_cost * |(dx / max_x, dy / max_y)| + diff_angle_cost * |dyaw|, in the foot frame."""

    lookup_name = "step_cost_heuristic"

    def configure(self, params: ParameterSet) -> None:
        xs = params.get_floats("step_range/x")
        ys = params.get_floats("step_range/y")
        sep = params.get_float("foot/separation", 0.22)
        self.step_cost = float(self.setting(params, "step_cost", 0.1))
        self.angle_cost = float(self.setting(params, "diff_angle_cost", 0.0))
        self.max_x = float(self.setting(params, "max_step_dist/x", max(abs(min(xs)), abs(max(xs)))))
        self.max_y = float(self.setting(params, "max_step_dist/y", max(0.5 * (max(ys) - sep), 1e-3)))

    def estimate(self, ctx, leg, x, y, z, yaw, stance=None):
        g = ctx.goal_foot(leg)
        c, s = np.cos(yaw), np.sin(yaw)
        ox, oy = g.x - x, g.y - y
        dx, dy = c * ox + s * oy, -s * ox + c * oy
        return (self.step_cost * np.sqrt((dx / self.max_x) ** 2 + (dy / self.max_y) ** 2)
                + self.angle_cost * np.abs(wrap_angle(g.yaw - yaw)))


PLUGINS = [EuclideanHeuristic, StepCostHeuristic]
