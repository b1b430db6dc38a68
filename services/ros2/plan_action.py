"""The PlanFootsteps action's goals: plan to a goal (the planner's progress as feedback), or with ``execute`` walk
there by the same rules as NavigateToPose: the goal ends when the robot stands, SUCCEEDED only at the goal."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from common.model.errors import ServiceError
from common.model.messages import Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from services.ros2.action import ABORTED, CANCELED, SUCCEEDED
from services.ros2.gateway import Translator
from services.ros2.walking import CANCELED as WALK_CANCELED
from services.ros2.walking import GoalWalker

#: how often a walking goal's feedback goes out (elapsed only: the planner's numbers belong to planning)
FEEDBACK_PERIOD = 0.5


class PlanFootstepsGoals:
    """The GoalHandler of ``footstep_msgs/action/PlanFootsteps``."""

    def __init__(self, tr: Translator, client: FootstepClient, walker: GoalWalker,
                 publish_plan: Callable[[dict[str, Any]], None],
                 check: Callable[[StepPlanRequest], str | None] = lambda _request: None):
        self.tr, self.client, self.walker, self.publish_plan = tr, client, walker, publish_plan
        self.check = check

    def accept(self, goal: Any, gid: bytes) -> tuple[StepPlanRequest, bool]:
        return self.tr.action_goal_to_request(goal, request_id=f"ros2-goal-{gid.hex()[:16]}"), bool(goal.execute)

    def failed(self, message: str, code: str = "INTERNAL") -> Any:
        return self.tr.action_result(None, (code, message))

    def run(self, job: tuple[StepPlanRequest, bool], feedback: Callable[[Any], None],
            cancel: threading.Event) -> tuple[int, Any]:
        request, execute = job
        started = time.monotonic()
        if cancel.is_set():
            return CANCELED, self.tr.action_result(None, ("CANCELLED", "cancelled before it started"))
        why = self.check(request)
        if why is not None:
            return ABORTED, self.tr.action_result(None, ("INVALID_GOAL", why))
        if execute:
            return self._walk(request, feedback, cancel, started)
        return self._plan(request, feedback, cancel, started)

    def _plan(self, request: StepPlanRequest, feedback: Callable[[Any], None], cancel: threading.Event,
              started: float) -> tuple[int, Any]:
        done = threading.Event()

        def watch_cancel() -> None:  # the planner knows this request by its own id
            while not done.is_set():
                if cancel.wait(0.1):
                    try:
                        self.client.request("planner/cancel", {"id": request.id}, timeout=1.0)
                    except ServiceError:
                        pass
                    return

        threading.Thread(target=watch_cancel, name="ros2-cancel", daemon=True).start()
        try:
            result = self.client.plan(request, on_feedback=lambda fb: feedback(
                self.tr.action_feedback(fb, time.monotonic() - started)))
            error = None
        except ServiceError as e:
            result, error = None, (e.code.value, e.message)
        finally:
            done.set()
        if result is not None and result.get("ok", True) and (result.get("plan") or {}).get("steps"):
            self.publish_plan(result)
        msg = self.tr.action_result(result, error)
        if cancel.is_set() and error is not None and error[0] == "CANCELLED":
            return CANCELED, msg
        return (SUCCEEDED if msg.status == "OK" else ABORTED), msg

    def _walk(self, request: StepPlanRequest, feedback: Callable[[Any], None], cancel: threading.Event,
              started: float) -> tuple[int, Any]:
        goal = request.goal if isinstance(request.goal, Pose) else request.goal.center()
        walk = self.walker.start(goal, request.waypoints)
        out = walk.follow(cancel, lambda: feedback(self.tr.action_feedback({}, time.monotonic() - started)),
                          FEEDBACK_PERIOD, 0.05)
        if out is None:
            return ABORTED, self.tr.action_result(walk.last_result, ("INTERNAL", "the navigation did not end"),
                                                  walk.walk_id)
        if out.reached:
            return SUCCEEDED, self.tr.action_result(out.result, None, out.walk_id)
        if out.state == WALK_CANCELED:
            return CANCELED, self.tr.action_result(out.result, ("CANCELLED", out.message), out.walk_id)
        return ABORTED, self.tr.action_result(out.result, (out.code or out.state, out.message), out.walk_id)
