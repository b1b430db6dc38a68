"""The PlanFootsteps action server, as rcl_action lays an action out on rmw_zenoh: three services
(``<action>/_action/send_goal``, ``cancel_goal``, ``get_result``) and two topics (``feedback``, and ``status``
transient local depth 1), five tokens in all, so ``ros2 action list`` and an action client see it.

It owns the goals' bookkeeping (UUIDs, status, results, get_result queries kept open until the result is ready);
the planning itself is the callable it is given.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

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
#: Goals planning at once; more are rejected (the planner works on one request at a time anyway).
MAX_ACTIVE = 4
REQUEST_LIMIT = 256 * 1024
# rcl_action's QoS: services and feedback reliable volatile depth 10, status transient local depth 1
SERVICE_QOS = wire.QoS(depth=10)


@dataclass
class Goal:
    """One accepted goal and what its clients wait for."""

    uuid: bytes
    request_id: str
    accepted_ns: int
    status: int = ACCEPTED
    result: Any = None
    waiting: list[tuple[zenoh.Query, wire.Attachment]] = field(default_factory=list)
    cancel: threading.Event = field(default_factory=threading.Event)


# run(request, execute, on_feedback, cancel) -> (planner result or None, (code, message) or None, walk id)
GoalRunner = Callable[[Any, bool, Callable[[dict[str, Any]], None], threading.Event],
                      tuple[dict[str, Any] | None, tuple[str, str] | None, int]]


class PlanAction:
    """Serves ``footstep_msgs/action/PlanFootsteps`` on ``name`` for ``node``."""

    def __init__(self, node: RosNode, tr: Translator, name: str, run: GoalRunner):
        self.node, self.tr, self.run = node, tr, run
        self.T = tr.T
        self._goals: OrderedDict[bytes, Goal] = OrderedDict()
        self._lock = threading.Lock()
        base = f"{name}/_action"
        a = types.ACTION
        node.service(f"{base}/send_goal", f"{a}_SendGoal", self._send_goal, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        node.service(f"{base}/cancel_goal", types.CANCEL, self._cancel_goal, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        node.service(f"{base}/get_result", f"{a}_GetResult", self._get_result, max_bytes=REQUEST_LIMIT, qos=SERVICE_QOS)
        self.feedback_pub = node.publisher(f"{base}/feedback", f"{a}_FeedbackMessage", wire.QoS(depth=10))
        self.status_pub = node.publisher(f"{base}/status", types.STATUS, wire.QOS_LATCHED)

    # ------------------------------------------------------------ services

    def _send_goal(self, q: zenoh.Query, data: bytes, att: wire.Attachment) -> None:
        a = types.ACTION
        req = self.tr.decode(data, f"{a}_SendGoal_Request")
        gid = bytes(np.asarray(req.goal_id.uuid, dtype=np.uint8))
        now = time.time_ns()
        accepted, reason = True, ""
        try:
            request = self.tr.action_goal_to_request(req.goal, request_id=f"ros2-goal-{gid.hex()[:16]}")
        except (Refused, ValueError) as e:
            accepted, reason = False, str(e)
        with self._lock:
            active = sum(1 for g in self._goals.values() if g.status not in TERMINAL)
            if accepted and (gid in self._goals or active >= MAX_ACTIVE):
                accepted, reason = False, "duplicate goal id" if gid in self._goals else f"{active} goals are running"
            if accepted:
                goal = Goal(gid, request.id, now)
                self._goals[gid] = goal
                self._forget_old()
        sec, nsec = divmod(now, 1_000_000_000)
        resp = self.T[f"{a}_SendGoal_Response"](accepted=accepted,
                                                stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))
        self.node.reply(q, self.tr.encode(resp, f"{a}_SendGoal_Response"), att)
        if not accepted:
            self.node.count("action: goals rejected", f"goal {gid.hex()}: {reason}")
            return
        self._publish_status()
        threading.Thread(target=self._execute, args=(goal, request, bool(req.goal.execute)),
                         name=f"ros2-goal-{gid.hex()[:8]}", daemon=True).start()

    def _get_result(self, q: zenoh.Query, data: bytes, att: wire.Attachment) -> None:
        req = self.tr.decode(data, f"{types.ACTION}_GetResult_Request")
        gid = bytes(np.asarray(req.goal_id.uuid, dtype=np.uint8))
        with self._lock:
            goal = self._goals.get(gid)
            if goal is not None and goal.status not in TERMINAL:
                goal.waiting.append((q, att))  # answered when the goal ends
                return
        if goal is None:
            self._answer_result(q, att, UNKNOWN, self.tr.action_result(None, ("UNKNOWN_GOAL", "no such goal")))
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

    def _execute(self, goal: Goal, request: Any, execute: bool) -> None:
        started = time.monotonic()
        with self._lock:
            if goal.status == ACCEPTED:
                goal.status = EXECUTING
        self._publish_status()

        def on_feedback(fb: dict[str, Any]) -> None:
            msg = self.T[f"{types.ACTION}_FeedbackMessage"](goal_id=self._uuid(goal.uuid),
                                                            feedback=self.tr.action_feedback(fb, time.monotonic() - started))
            self.feedback_pub.put(self.tr.encode(msg, f"{types.ACTION}_FeedbackMessage"))

        try:
            result, error, walk_id = self.run(request, execute, on_feedback, goal.cancel)
        except Exception as e:  # the runner's bug ends this goal, not the server
            log.exception("ros2: PlanFootsteps goal %s failed", goal.uuid.hex())
            result, error, walk_id = None, ("INTERNAL", f"{type(e).__name__}: {e}"), -1
        msg = self.tr.action_result(result, error, walk_id)
        if goal.cancel.is_set() and (error is None or error[0] in ("CANCELLED", "CANCELED")):
            status = CANCELED if error is not None else SUCCEEDED
        else:
            status = SUCCEEDED if msg.status == "OK" else ABORTED
        with self._lock:
            goal.status, goal.result = status, msg
            waiting, goal.waiting = goal.waiting, []
        self._publish_status()
        for q, att in waiting:
            try:
                self._answer_result(q, att, status, msg)
            except Exception as e:  # that client gave up waiting; the others still get their answer
                self.node.count("action: result not delivered", f"{type(e).__name__}: {e}")

    def _answer_result(self, q: zenoh.Query, att: wire.Attachment, status: int, result: Any) -> None:
        a = types.ACTION
        resp = self.T[f"{a}_GetResult_Response"](status=status, result=result)
        self.node.reply(q, self.tr.encode(resp, f"{a}_GetResult_Response"), att)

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

    def close(self) -> None:
        """Answer every waiting get_result (the server is going away) so no client waits for nothing."""
        with self._lock:
            pending = [(g, w) for g in self._goals.values() for w in g.waiting]
            for g in self._goals.values():
                g.waiting = []
                g.cancel.set()
        for _g, (q, att) in pending:
            try:
                self._answer_result(q, att, ABORTED, self.tr.action_result(None, ("CANCELLED", "the gateway stopped")))
            except Exception:
                pass
