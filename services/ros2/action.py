"""An action server as rcl_action lays an action out on rmw_zenoh: three services (``<action>/_action/send_goal``,
``cancel_goal``, ``get_result``) and two topics (``feedback``, and ``status`` transient local depth 1), five tokens
in all, so ``ros2 action list`` and an action client see it.

``ActionServer`` owns the goals' bookkeeping (UUIDs, status, results, get_result queries kept open until the result
is ready, cancel as CANCELING then the handler's end); what a goal does is its ``GoalHandler``'s: PlanFootsteps'
(``plan_action``) and NavigateToPose's (``navigate_action``).
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import zenoh

from services.ros2 import types, wire
from services.ros2.gateway import Refused, Translator
from services.ros2.node import RosNode

log = logging.getLogger("footstep.ros2")
UNKNOWN, ACCEPTED, EXECUTING, CANCELING, SUCCEEDED, CANCELED, ABORTED = range(7)
TERMINAL = (SUCCEEDED, CANCELED, ABORTED)
#: Goals whose results are kept for get_result; older finished goals are forgotten first.
MAX_GOALS = 64
#: Goals running at once; more are rejected (the planner works on one request at a time anyway).
MAX_ACTIVE = 4
REQUEST_LIMIT = 256 * 1024
# rcl_action's QoS: services and feedback reliable volatile depth 10, status transient local depth 1
SERVICE_QOS = wire.QoS(depth=10)


class GoalHandler(Protocol):
    """What one action's goals do; the server calls ``accept`` in the send_goal request and ``run`` in a thread."""

    def accept(self, goal: Any, gid: bytes) -> Any:
        """The job of a goal message; Refused (or ValueError) rejects the goal with that reason."""

    def run(self, job: Any, feedback: Callable[[Any], None], cancel: threading.Event) -> tuple[int, Any]:
        """Do the job: (SUCCEEDED, ABORTED or CANCELED, the result message); ``feedback`` publishes a Feedback
        message; ``cancel`` is set when a client cancels the goal or the server closes."""

    def failed(self, message: str, code: str = "INTERNAL") -> Any:
        """The result message of a goal the server ends itself: its handler failed (INTERNAL), the gateway stopped
        (CANCELLED), or a get_result for a goal it does not know (UNKNOWN_GOAL)."""


@dataclass
class Goal:
    """One accepted goal and what its clients wait for."""

    uuid: bytes
    accepted_ns: int
    status: int = ACCEPTED
    result: Any = None
    waiting: list[tuple[zenoh.Query, wire.Attachment]] = field(default_factory=list)
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    ended_at: float | None = None  # monotonic, when its terminal status went out


class ActionServer:
    """Serves action ``action_type`` (``pkg/action/Name``) on ``name`` for ``node``, its goals run by ``handler``."""

    def __init__(self, node: RosNode, tr: Translator, name: str, action_type: str, handler: GoalHandler):
        self.node, self.tr, self.handler, self.a = node, tr, handler, action_type
        self.T = tr.T
        self.name = name
        self._goals: OrderedDict[bytes, Goal] = OrderedDict()
        self._lock = threading.Lock()
        self._closed = False
        base = f"{name}/_action"
        a = action_type
        node.service(f"{base}/send_goal", f"{a}_SendGoal", self._send_goal, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        node.service(f"{base}/cancel_goal", types.CANCEL, self._cancel_goal, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        node.service(f"{base}/get_result", f"{a}_GetResult", self._get_result, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        self.feedback_pub = node.publisher(f"{base}/feedback", f"{a}_FeedbackMessage", wire.QoS(depth=10))
        self.status_pub = node.publisher(f"{base}/status", types.STATUS, wire.QOS_LATCHED)

    # ------------------------------------------------------------ services

    def _send_goal(self, q: zenoh.Query, data: bytes, att: wire.Attachment) -> None:
        a = self.a
        req = self.tr.decode(data, f"{a}_SendGoal_Request")
        gid = bytes(np.asarray(req.goal_id.uuid, dtype=np.uint8))
        now = time.time_ns()
        accepted, reason, job = True, "", None
        try:
            job = self.handler.accept(req.goal, gid)
        except (Refused, ValueError) as e:
            accepted, reason = False, str(e)
        with self._lock:
            active = sum(1 for g in self._goals.values() if g.status not in TERMINAL)
            if accepted and (gid in self._goals or active >= MAX_ACTIVE or self._closed):
                accepted = False
                reason = ("duplicate goal id" if gid in self._goals else "the gateway is stopping" if self._closed
                          else f"{active} goals are running")
            if accepted:
                goal = Goal(gid, now)
                self._goals[gid] = goal
                self._forget_old()
        sec, nsec = divmod(now, 1_000_000_000)
        resp = self.T[f"{a}_SendGoal_Response"](accepted=accepted,
                                                stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))
        self.node.reply(q, self.tr.encode(resp, f"{a}_SendGoal_Response"), att)
        if not accepted:
            self.node.count(f"{self.name}: goals rejected", f"goal {gid.hex()}: {reason}")
            return
        self._publish_status()
        goal.thread = threading.Thread(target=self._execute, args=(goal, job), name=f"ros2-goal-{gid.hex()[:8]}",
                                       daemon=True)
        goal.thread.start()

    def _get_result(self, q: zenoh.Query, data: bytes, att: wire.Attachment) -> None:
        req = self.tr.decode(data, f"{self.a}_GetResult_Request")
        gid = bytes(np.asarray(req.goal_id.uuid, dtype=np.uint8))
        with self._lock:
            goal = self._goals.get(gid)
            if goal is not None and goal.status not in TERMINAL:
                goal.waiting.append((q, att))  # answered when the goal ends
                return
        if goal is None:
            self._answer_result(q, att, UNKNOWN, self.handler.failed("no such goal", "UNKNOWN_GOAL"))
        else:
            self._answer_result(q, att, goal.status, goal.result)

    def _cancel_goal(self, q: zenoh.Query, data: bytes, att: wire.Attachment) -> None:
        req = self.tr.decode(data, f"{types.CANCEL}_Request")
        gid = bytes(np.asarray(req.goal_info.goal_id.uuid, dtype=np.uint8))
        before = req.goal_info.stamp.sec * 1_000_000_000 + req.goal_info.stamp.nanosec
        R = self.T[f"{types.CANCEL}_Response"]
        with self._lock:
            if any(gid):
                chosen = [g for g in self._goals.values() if g.uuid == gid or (before and g.accepted_ns <= before)]
            else:
                chosen = [g for g in self._goals.values() if not before or g.accepted_ns <= before]
            known = bool(chosen)
            canceling = [g for g in chosen if g.status not in TERMINAL]
            for g in canceling:
                g.status = CANCELING
                g.cancel.set()
        code = R.ERROR_NONE if canceling else (R.ERROR_GOAL_TERMINATED if known else R.ERROR_UNKNOWN_GOAL_ID)
        resp = R(return_code=code, goals_canceling=[self._goal_info(g) for g in canceling])
        self.node.reply(q, self.tr.encode(resp, f"{types.CANCEL}_Response"), att)
        if canceling:
            self._publish_status()

    # ------------------------------------------------------------ goals

    def _execute(self, goal: Goal, job: Any) -> None:
        with self._lock:
            if goal.status == ACCEPTED:
                goal.status = EXECUTING
        self._publish_status()

        def feedback(msg: Any) -> None:
            fm = self.T[f"{self.a}_FeedbackMessage"](goal_id=self._uuid(goal.uuid), feedback=msg)
            self.feedback_pub.put(self.tr.encode(fm, f"{self.a}_FeedbackMessage"))

        try:
            status, result = self.handler.run(job, feedback, goal.cancel)
        except Exception as e:  # the handler's bug ends this goal, not the server
            log.exception("ros2: %s goal %s failed", self.a, goal.uuid.hex())
            status, result = ABORTED, self.handler.failed(f"{type(e).__name__}: {e}")
        if status not in TERMINAL:
            status, result = ABORTED, self.handler.failed(f"the goal ended in status {status}")
        if self._closed and status == CANCELED:  # nobody cancelled it: the gateway went away
            status, result = ABORTED, self.handler.failed("the gateway stopped", "CANCELLED")
        with self._lock:
            goal.status, goal.result = status, result
            waiting, goal.waiting = goal.waiting, []
        self._publish_status()
        goal.ended_at = time.monotonic()
        for q, att in waiting:
            try:
                self._answer_result(q, att, status, result)
            except Exception as e:  # that client gave up waiting; the others still get their answer
                self.node.count(f"{self.name}: result not delivered", f"{type(e).__name__}: {e}")

    def _answer_result(self, q: zenoh.Query, att: wire.Attachment, status: int, result: Any) -> None:
        resp = self.T[f"{self.a}_GetResult_Response"](status=status, result=result)
        self.node.reply(q, self.tr.encode(resp, f"{self.a}_GetResult_Response"), att)

    def _forget_old(self) -> None:
        while len(self._goals) > MAX_GOALS:
            victim = next((k for k, g in self._goals.items() if g.status in TERMINAL), None)
            if victim is None:
                return
            del self._goals[victim]

    def _uuid(self, gid: bytes) -> Any:
        return self.T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(gid, dtype=np.uint8).copy())

    def _goal_info(self, g: Goal) -> Any:
        sec, nsec = divmod(g.accepted_ns, 1_000_000_000)
        return self.T["action_msgs/msg/GoalInfo"](goal_id=self._uuid(g.uuid),
                                                  stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))

    def _publish_status(self) -> None:
        with self._lock:
            statuses = [self.T["action_msgs/msg/GoalStatus"](goal_info=self._goal_info(g), status=g.status)
                        for g in self._goals.values()]
        msg = self.T[types.STATUS](status_list=statuses)
        self.status_pub.put(self.tr.encode(msg, types.STATUS))

    def close(self, timeout: float = 3.0) -> None:
        """Cancel every running goal and let its handler end it (a walk stops), then answer whatever still waits
        (the server is going away) so no client waits for nothing."""
        with self._lock:
            self._closed = True
            running = [g for g in self._goals.values() if g.status not in TERMINAL]
            for g in running:
                g.cancel.set()
        end = time.monotonic() + timeout
        for g in running:
            if g.thread is not None:
                g.thread.join(max(0.0, end - time.monotonic()))
        with self._lock:
            pending = [(g, w) for g in self._goals.values() for w in g.waiting]
            for g in self._goals.values():
                g.waiting = []
        for _g, (q, att) in pending:
            try:
                self._answer_result(q, att, ABORTED, self.handler.failed("the gateway stopped", "CANCELLED"))
            except Exception:
                pass
