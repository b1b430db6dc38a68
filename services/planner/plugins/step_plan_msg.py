"""StepPlanMsg plugins: the robot-specific ``data`` of steps and plans."""
from __future__ import annotations

import numpy as np

from common.model.messages import Step, StepPlan
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, StepPlanMsgPlugin
from services.planner.core.state import FootPose


def contact_hull(step: Step) -> list[list[float]]:
    """World corners of the step's supported sole polygon (``support_polygon``, on the sole's plane)."""
    if not step.support_polygon:
        return []
    from common.model import geometry as geo
    r = geo.rot_matrix_from_quat(step.foot.pose.orientation)
    poly = np.asarray(step.support_polygon, np.float64)
    pts = np.column_stack([poly, np.zeros(len(poly))]) @ r.T + step.foot.pose.position
    return [[float(v) for v in p] for p in pts]


class DefaultStepPlanMsg(StepPlanMsgPlugin):
    """Swing and lift height, swing start, and the supported sole's contact hull in the world for a generic walking
    controller."""

    lookup_name = "default_step_plan_msg"

    def configure(self, params: ParameterSet) -> None:
        self.size = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
        self.robot = params.get_str("robot", "generic")

    def fill_step(self, ctx: PlanningContext, step: Step, before: FootPose, stance: FootPose) -> None:
        z = step.foot.pose.z
        step.data.update({"swing_height": float(step.swing_height),
                          "lift_height": float(step.swing_height + max(0.0, z - before.z)),
                          "swing_start": [before.x, before.y, before.z],
                          "contact_hull": contact_hull(step)})

    def fill_plan(self, ctx: PlanningContext, plan: StepPlan) -> None:
        plan.data.update({"robot": self.robot, "mode": ctx.mode})


class Thormang3StepPlanMsg(StepPlanMsgPlugin):
    """THOR-MANG 3 (ROBOTIS) timing: absolute step times from a start phase, DSP ratio and foot z swap."""

    lookup_name = "thormang3_step_plan_msg"

    def configure(self, params: ParameterSet) -> None:
        self.start_time = float(self.setting(params, "start_phase_time", 3.2))
        self.dsp_ratio = float(self.setting(params, "dsp_ratio", 0.2))
        self.body_z_swap = float(self.setting(params, "body_z_swap", 0.01))
        self.end_time = float(self.setting(params, "end_phase_time", 1.0))

    def fill_step(self, ctx: PlanningContext, step: Step, before: FootPose, stance: FootPose) -> None:
        step.data.update({"foot_z_swap": float(step.swing_height), "dsp_ratio": self.dsp_ratio,
                          "body_z_swap": self.body_z_swap, "moving_foot": step.foot.leg})

    def fill_plan(self, ctx: PlanningContext, plan: StepPlan) -> None:
        t = self.start_time
        for s in plan.steps:
            t += s.step_duration
            s.data["abs_step_time"] = t
        plan.data.update({"robot": "thormang3", "end_time": t + self.end_time})


PLUGINS = [DefaultStepPlanMsg, Thormang3StepPlanMsg]
