"""Nav2's ``nav2_msgs/action/NavigateToPose`` served by the gateway: the goal pose is walked to with the live loop's
navigation (``walking``), so a behaviour tree, RViz's Nav2 panel or ``ros2 action send_goal`` drive the robot.

- SUCCEEDED only once the robot stands at the goal (navigation REACHED and step control's walk ended);
- ABORTED with ``error_code`` and ``error_msg`` when the walk cannot get there, or a newer goal preempts it;
- cancel: CANCELING at once, then the walk stops after the step in flight and the goal ends CANCELED;
- feedback every ``FEEDBACK_PERIOD``: the stance centre, the straight-line distance to the goal, the time since the
  goal came, the step durations left in the walk's plan, and the replans stitched in (Nav2's "recoveries").
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.model.messages import Pose, StepPlanRequest
from services.ros2 import types
from services.ros2.action import ABORTED, CANCELED, SUCCEEDED
from services.ros2.gateway import Refused, Translator
from services.ros2.walking import CANCELED as WALK_CANCELED
from services.ros2.walking import GoalWalker, Walk, WalkOutcome

FEEDBACK_PERIOD = 0.2
#: Nav2's error codes for how a walk ended: its own (NavigateToPose: UNKNOWN, TIMEOUT) and its planner's and
#: controller's, which a BT navigator reports when they fail (ComputePathToPose NO_VALID_PATH, FollowPath UNKNOWN)
UNKNOWN, TIMEOUT, GOAL_OUTSIDE_MAP, NO_VALID_PATH, CONTROLLER_FAILED = 9000, 9003, 204, 208, 100
ERROR_CODES = {"NO_PLAN": NO_VALID_PATH, "UNREACHABLE": NO_VALID_PATH, "WALK_FAILED": CONTROLLER_FAILED,
               "TIMEOUT": TIMEOUT}


def duration(T: dict[str, Any], seconds: float) -> Any:
    """A builtin_interfaces/Duration of ``seconds`` (non-negative, whole nanoseconds)."""
    ns = int(round(max(0.0, seconds) * 1e9))
    return T["builtin_interfaces/msg/Duration"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class NavigateToPoseGoals:
    """The GoalHandler of ``nav2_msgs/action/NavigateToPose``; ``goal_pose`` turns the goal's PoseStamped into the
    stance-centre pose to walk to (Refused for a pose the gateway cannot use)."""

    def __init__(self, tr: Translator, walker: GoalWalker, goal_pose: Callable[[Any], Pose],
                 check: Callable[[StepPlanRequest], str | None] = lambda _request: None):
        self.tr, self.walker, self.goal_pose, self.check = tr, walker, goal_pose, check
        self.T = tr.T
        self._has_error_code = "error_code" in {n for n, _ in tr.ts.fielddefs[f"{types.NAVIGATE}_Result"][1]}
        self._warm_up()

    def _warm_up(self) -> None:
        """Serialise the action's messages once: rosbags builds a type's serialiser on first use (tens of ms), which
        the first goal's feedback and result should not pay."""
        a = types.NAVIGATE
        uuid = self.T["unique_identifier_msgs/msg/UUID"](uuid=np.zeros(16, dtype=np.uint8))
        fb = self.T[f"{a}_Feedback"](current_pose=self.T[types.POSE](header=self.tr.header(0), pose=self.tr.pose(Pose())),
                                     navigation_time=duration(self.T, 0.0), estimated_time_remaining=duration(self.T, 0.0),
                                     number_of_recoveries=0, distance_remaining=0.0)
        for msg, name in ((self.T[f"{a}_FeedbackMessage"](goal_id=uuid, feedback=fb), f"{a}_FeedbackMessage"),
                          (self.T[f"{a}_GetResult_Response"](status=0, result=self.failed("")), f"{a}_GetResult_Response")):
            self.tr.decode(self.tr.encode(msg, name), name)

    def accept(self, goal: Any, gid: bytes) -> Pose:
        if goal.behavior_tree.strip():
            raise Refused("this gateway runs no behavior trees; behavior_tree must be empty")
        return self.goal_pose(goal.pose)

    def result(self, code: int, message: str) -> Any:
        R = self.T[f"{types.NAVIGATE}_Result"]
        if self._has_error_code:
            return R(error_code=int(code), error_msg=message[:1000])
        return R(result=self.T["std_msgs/msg/Empty"]())  # Humble's NavigateToPose has no error fields

    def failed(self, message: str, code: str = "INTERNAL") -> Any:
        return self.result(UNKNOWN, message)

    def feedback(self, walk: Walk, goal: Pose, started: float) -> Any:
        """The Feedback message of ``walk`` now."""
        feet = self.walker.view.feet
        centre = feet.center() if feet is not None else None
        rep = walk.report
        if centre is not None:
            dist = math.hypot(goal.x - centre.x, goal.y - centre.y)
        else:
            dist = rep.distance_to_go_m if rep is not None and rep.distance_to_go_m is not None else float("nan")
        current = self.T[types.POSE](header=self.tr.header(time.time_ns()), pose=self.tr.pose(centre or Pose()))
        return self.T[f"{types.NAVIGATE}_Feedback"](
            current_pose=current, navigation_time=duration(self.T, time.monotonic() - started),
            estimated_time_remaining=duration(self.T, walk.remaining_time()),
            number_of_recoveries=min(int(rep.stitched) if rep is not None else 0, 32767),
            distance_remaining=float(dist))

    def run(self, goal: Pose, feedback: Callable[[Any], None], cancel: threading.Event) -> tuple[int, Any]:
        started = time.monotonic()
        if cancel.is_set():
            return CANCELED, self.result(0, "cancelled before it started")
        why = self.check(StepPlanRequest(goal=goal))
        if why is not None:  # ComputePathToPose's GOAL_OUTSIDE_MAP: the goal cannot be planned to at all
            return ABORTED, self.result(GOAL_OUTSIDE_MAP, f"INVALID_GOAL: {why}")
        walk = self.walker.start(goal)
        out = walk.follow(cancel, lambda: feedback(self.feedback(walk, goal, started)), FEEDBACK_PERIOD, 0.02)
        if out is not None and not out.reached and out.state != WALK_CANCELED:
            feedback(self.feedback(walk, goal, started))
        return self.ending(out)

    def ending(self, out: WalkOutcome | None) -> tuple[int, Any]:
        """The goal's status and result for how its walk ended."""
        if out is None:
            return ABORTED, self.result(UNKNOWN, "the navigation did not end")
        if out.reached:
            return SUCCEEDED, self.result(0, "")
        if out.state == WALK_CANCELED:
            return CANCELED, self.result(0, out.message)
        if out.state == "PREEMPTED":
            return ABORTED, self.result(UNKNOWN, "preempted by a newer goal")
        if out.state == "CLOSED":
            return ABORTED, self.result(UNKNOWN, "the gateway stopped")
        return ABORTED, self.result(ERROR_CODES.get(out.code, UNKNOWN), f"{out.code}: {out.message}")
