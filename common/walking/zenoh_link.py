"""The navigation loop's service calls over Zenoh (``NavigationLink``), and ``walk_to``: navigation in one call.

    from common.walking.zenoh_link import walk_to
    report = walk_to(session, "footstep", Pose.from_xyz_rpy(5.0, 0.0, 0.0))

Every call has a timeout; the subscriptions are undeclared by ``close``.
"""
from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest
from common.model.schemas import max_items
from common.pluginlib.config import parameter_sets
from common.pluginlib.params import ParameterSet
from common.runtime.client import request_once
from common.runtime.teardown import release_all
from common.walking.navigation_link import BodyPathAnswer, NavigationSettings, PlanOutcome, error_outcome
from common.walking.reachability import ReachabilityModel
from common.walking.reachability_sets import ReachabilitySets, params_fetcher
from common.walking.walk_driver import Navigator
from common.walking.walk_report import NavigationReport

#: Seconds a plan request may take beyond its planning budget (queue, terrain wait, the reply).
PLAN_SLACK = 5.0
#: Most navigation progress messages a second.
REPORT_RATE = 5.0
#: Seconds a body path query may take beyond its search time.
BODY_PATH_SLACK = 1.0
#: ``body_path/min_distance`` when the planner's set has none (the shipped sets' value).
BODY_PATH_DISTANCE = 3.0


class ZenohNavigationLink:
    """The planner, step control and params of one namespace, for the navigation loop."""

    def __init__(self, session: zenoh.Session, namespace: str = "footstep"):
        self.session = session
        self.ns = namespace.strip("/")
        self._lock = threading.Condition()
        self._planning: set[str] = set()  # ids of this link's plan requests not answered yet
        self._feet: Feet | None = None
        self._fb: dict[str, Any] | None = None
        self._fb_new = False
        self._woken = False  # wake() was called: feedback() returns at once, with None if none is new
        self._updates = 0
        self._last_report = 0.0
        self._report_pub = session.declare_publisher(self._key("step_control/navigation"))
        self._subs = [session.declare_subscriber(self._key("robot/feet"), self._on_feet),
                      session.declare_subscriber(self._key("step_control/feedback"), self._on_feedback),
                      session.declare_subscriber(self._key("terrain/update"), self._on_update)]
        self.reach = ReachabilitySets(params_fetcher(self.get), parameter_sets)
        self._body_distance: float | None = None

    def _key(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}"

    # -- subscriptions ------------------------------------------------------------------------------------

    @staticmethod
    def _decode(s: zenoh.Sample) -> Any:
        return codec.decode(s.payload.to_bytes(), str(s.encoding))[0]

    def _on_feet(self, s: zenoh.Sample) -> None:
        try:
            feet = Feet.from_dict(self._decode(s))
        except (codec.DecodeError, KeyError, TypeError, ValueError):
            return
        with self._lock:
            self._feet = feet
            self._lock.notify_all()

    def _on_feedback(self, s: zenoh.Sample) -> None:
        try:
            fb = self._decode(s)
        except codec.DecodeError:
            return
        if not isinstance(fb, dict):
            return
        with self._lock:
            if self._fb is None or int(fb.get("seq", 0)) >= int(self._fb.get("seq", 0)) \
                    or fb.get("walk_id") != self._fb.get("walk_id"):
                self._fb = fb
                self._fb_new = True
                self._lock.notify_all()

    def _on_update(self, _s: zenoh.Sample) -> None:
        with self._lock:
            self._updates += 1

    # -- requests -------------------------------------------------------------------------------------------

    def get(self, suffix: str, request: Any = None, timeout: float = 5.0) -> Any:
        """The reply object of ``{ns}/{suffix}``; ServiceError for an error reply (kept as its ``reply``) or none
        in time."""
        return request_once(self.session, self._key(suffix), request, timeout=timeout)

    # -- NavigationLink -----------------------------------------------------------------------------------

    def feet(self, timeout: float = 10.0) -> Feet:
        end = time.monotonic() + timeout
        with self._lock:
            while self._feet is None:
                left = end - time.monotonic()
                if left <= 0:
                    raise ServiceError(ErrorCode.TIMEOUT, f"no {self.ns}/robot/feet within {timeout:g} s (is "
                                                          "step_control up?)")
                self._lock.wait(left)
            return self._feet.copy()

    def feedback(self, timeout: float) -> dict[str, Any] | None:
        end = time.monotonic() + timeout
        with self._lock:
            while not self._fb_new:
                left = end - time.monotonic()
                if left <= 0 or self._woken:
                    self._woken = False
                    return None
                self._lock.wait(left)
            self._woken = False
            self._fb_new = False
            return dict(self._fb or {})

    def wake(self) -> None:
        """End the wait of ``feedback`` now (a replan finished: the loop stitches it without waiting for the next
        feedback)."""
        with self._lock:
            self._woken = True
            self._lock.notify_all()

    def latest_feedback(self) -> dict[str, Any]:
        """The newest step_control feedback received (empty before the first), without waiting."""
        with self._lock:
            return dict(self._fb or {})

    def map_version(self) -> int:
        with self._lock:
            return self._updates

    def check_goals(self, start: Feet, goals: list[Pose], mode: str,
                    diagnose: bool = False) -> list[tuple[bool, str, str, bool]]:
        """The planner's verdicts, asked in requests of at most the schema's ``maxItems`` goals each."""
        most = max_items("planner_check_goal", "goals")
        out: list[tuple[bool, str, str, bool]] = []
        for i in range(0, len(goals), most):
            part = goals[i:i + most]
            try:
                obj = self.get("planner/check_goal", {"start": start.to_dict(), "goals": [g.to_dict() for g in part],
                                                      "mode": mode, "connected": True, "diagnose": diagnose}, 5.0)
            except ServiceError as e:
                out += [(False, e.message, "", False)] * len(part)
                continue
            out += [(bool(r.get("ok")), str(r.get("reason", "")), str(r.get("reason_code", "")),
                     bool(r.get("final"))) for r in obj.get("results", [])]
        return out

    def plan(self, start: Feet, goal: Pose, first_leg: str, budget: float, first_solution_only: bool,
             mode: str) -> PlanOutcome:
        req = StepPlanRequest(id=f"nav-{uuid.uuid4().hex[:8]}", goal=goal, start=start, start_foot=first_leg,
                              max_planning_time=budget, first_solution_only=first_solution_only, mode=mode)
        t0 = time.monotonic()
        with self._lock:
            self._planning.add(req.id)
        try:
            obj = self.get("planner/plan", req.to_dict(), budget + PLAN_SLACK)
        except ServiceError as e:
            return error_outcome(e, time.monotonic() - t0, (e.reply or {}).get("result"))
        finally:
            with self._lock:
                self._planning.discard(req.id)
        return PlanOutcome(StepPlan.from_dict(obj["plan"]), stats=obj.get("stats", {}),
                           round_trip_s=time.monotonic() - t0)

    def cancel_plans(self) -> None:
        with self._lock:
            ids = list(self._planning)
        for rid in ids:
            try:
                self.get("planner/cancel", {"id": rid}, 1.0)
            except ServiceError:  # answered meanwhile, or no planner: nothing to cancel
                pass

    def reachability(self, plan: StepPlan) -> ReachabilityModel:
        return self.reach.model_for(plan)

    def body_path(self, start: Feet, goal: Pose, waypoints: Sequence[Pose] = (),
                  max_time: float = 0.2) -> BodyPathAnswer:
        req: dict[str, Any] = {"id": f"nav-bp-{uuid.uuid4().hex[:8]}", "start": start.to_dict(),
                               "goal": goal.to_dict(), "max_time": float(max_time)}
        if waypoints:
            req["waypoints"] = [p.to_dict() for p in waypoints]
        timeout = max_time + BODY_PATH_SLACK
        t0 = time.monotonic()
        try:
            obj = self.get("planner/body_path", req, timeout)
        except ServiceError as e:
            if e.code != ErrorCode.TIMEOUT:
                raise
            raise ServiceError(ErrorCode.TIMEOUT, f"no body path from {self._key('planner/body_path')} within "
                                                  f"{timeout:g} s (is the planner up, with a body path planner in "
                                                  f"its plugin set?): {e.message}") from None
        return BodyPathAnswer.from_dict(obj, time.monotonic() - t0)

    def body_path_distance(self) -> float:
        if self._body_distance is None:
            try:
                reply = self.get("params/active/planner", timeout=2.0)
                ps = ParameterSet.from_dict(reply.get("parameter_set", reply))
                self._body_distance = float(ps.get("body_path/min_distance", BODY_PATH_DISTANCE))
            except (ServiceError, AttributeError, KeyError, TypeError, ValueError):
                return BODY_PATH_DISTANCE  # asked again next time: the params service may come up
        return self._body_distance

    def execute(self, plan: StepPlan, mode: str) -> dict[str, Any]:
        return self.get("step_control/execute", {"plan": plan.to_dict(), "mode": mode}, 10.0)

    def command(self, command: str) -> dict[str, Any]:
        return self.get("step_control/command", {"command": command}, 3.0)

    def report(self, progress: dict[str, Any]) -> None:
        now = time.monotonic()
        final = progress.get("state") in ("REACHED", "FAILED", "STOPPED")
        if not final and now - self._last_report < 1.0 / REPORT_RATE:
            return
        self._last_report = now
        self._report_pub.put(codec.encode(progress, codec.MSGPACK),
                             encoding=zenoh.Encoding(codec.zenoh_encoding(codec.MSGPACK)))

    def close(self) -> None:
        release_all([*self._subs, self._report_pub])


def walk_to(session: zenoh.Session, namespace: str, goal: Pose, *, settings: NavigationSettings | None = None,
            stop: threading.Event | None = None, say: Callable[[str], None] | None = None,
            on_progress: Callable[[NavigationReport], None] | None = None,
            waypoints: Sequence[Pose] = ()) -> NavigationReport:
    """Walk the robot of ``namespace`` through ``waypoints`` to ``goal`` (stance-centre poses in the world frame)
    and return what happened. Blocks until the goal is reached, navigation gives up, or ``stop`` is set (the walk
    itself is left to the caller to stop or pause; step control keeps it safe)."""
    link = ZenohNavigationLink(session, namespace)
    try:
        return Navigator(link, settings, say=say, on_progress=on_progress).walk_to(goal, stop, waypoints)
    finally:
        link.close()
