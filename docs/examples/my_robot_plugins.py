"""Plugins for a new robot, ``my_robot``: its step payload (planner) and its walking controller (step_control)."""
from __future__ import annotations

import queue
from typing import Any

from common.model.messages import Foot, Step, StepPlan
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, StepPlanMsgPlugin
from services.planner.core.state import FootPose
from services.step_control.controller_plugins import StepControllerPlugin


class MyRobotStepPlanMsg(StepPlanMsgPlugin):
    """Ankle targets and a three-point swing path, the way my_robot's controller takes steps."""

    lookup_name = "my_robot_step_plan_msg"

    def configure(self, params: ParameterSet) -> None:
        self.ankle_height = float(self.setting(params, "ankle_height", 0.05))

    def fill_step(self, ctx: PlanningContext, step: Step, before: FootPose, stance: FootPose) -> None:
        x, y, z = (float(v) for v in step.foot.pose.position)
        start = [float(before.x), float(before.y), float(before.z)]
        apex = [(start[0] + x) / 2, (start[1] + y) / 2, max(z, start[2]) + float(step.swing_height)]
        step.data.update(ankle=[x, y, z + self.ankle_height], swing_path=[start, apex, [x, y, z]])

    def fill_plan(self, ctx: PlanningContext, plan: StepPlan) -> None:
        plan.data["robot"] = "my_robot"


class MyRobotController(StepControllerPlugin):
    """Hands steps to my_robot's driver through a bounded outbox; the driver calls ``done`` per step."""

    lookup_name = "my_robot_controller"

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self.outbox: queue.Queue[dict[str, Any]] = queue.Queue(maxsize=int(self.param("max_pending", 8)))
        self.pending: dict[int, Step] = {}

    def execute_step(self, step: Step) -> None:
        self.pending[step.index] = step.copy()
        self.outbox.put_nowait({"index": step.index, "ankle": step.data.get("ankle"), "duration": step.step_duration})

    def done(self, index: int, ok: bool = True, message: str = "", foot: Foot | None = None) -> None:
        """The driver's callback: step ``index`` ended; ``foot``: where it actually landed (None: as planned)."""
        step = self.pending.pop(index, None)
        if step is not None:
            self.report(step, ok, message, foot)
