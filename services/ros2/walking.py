"""Walking a ROS goal with the live loop's navigation library (``common/walking/navigation.py``).

The gateway plans nothing itself: a goal starts a ``Navigator`` (farthest accepted stance on mapped ground, replans
stitched in while walking). Every plan it hands to step control, the first and each stitched replan, is passed to
``on_plan`` so that RViz sees the path the robot is really walking.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

from common.model.errors import ServiceError
from common.model.messages import Pose, StepPlan
from common.runtime.client import FootstepClient
from common.walking.navigation import NavigationReport, NavigationSettings, Navigator, PlanOutcome
from common.walking.zenoh_link import ZenohNavigationLink

log = logging.getLogger("footstep.ros2")
#: how long a goal waits for its first plan to reach step control before the gateway answers without it
FIRST_PLAN_TIMEOUT = 30.0
#: how long a stopped navigation may take to return before the next goal starts anyway
STOP_JOIN = 3.0


class PublishingLink:
    """A navigation link that tells the gateway about every plan step control accepted."""

    def __init__(self, link: ZenohNavigationLink, on_executed: Callable[[StepPlan, dict[str, Any], dict], None]):
        self._link = link
        self._on_executed = on_executed
        self._last_stats: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)

    def plan(self, *args: Any, **kwargs: Any) -> PlanOutcome:
        out = self._link.plan(*args, **kwargs)
        self._last_stats = dict(out.stats)
        return out

    def execute(self, plan: StepPlan, mode: str) -> dict[str, Any]:
        reply = self._link.execute(plan, mode)
        try:
            self._on_executed(plan, self._last_stats, reply)
        except Exception:  # publishing to ROS must never break the walk
            log.exception("ros2: publishing a walked plan failed")
        return reply


class GoalWalker:
    """One navigation at a time for the gateway; a new goal stops the one before it (after the step in flight)."""

    def __init__(self, client: FootstepClient, on_plan: Callable[[dict[str, Any]], None],
                 settings: NavigationSettings | None = None):
        self.client = client
        self.on_plan = on_plan
        self.settings = settings
        self._lock = threading.Lock()
        self._stop: threading.Event | None = None
        self._thread: threading.Thread | None = None
        self.last_report: NavigationReport | None = None

    def stop(self, stop_walk: bool = True) -> None:
        """End the running navigation, and with ``stop_walk`` the walk it started."""
        with self._lock:
            stop, thread = self._stop, self._thread
            self._stop = self._thread = None
        if stop is None or thread is None:
            return
        stop.set()
        thread.join(STOP_JOIN)
        if stop_walk:
            try:
                self.client.request("step_control/command", {"command": "stop"}, timeout=3.0)
            except ServiceError as e:
                log.info("ros2: stopping the previous walk: %s", e.message)

    def walk(self, goal: Pose, first_plan: Callable[[dict[str, Any]], None] | None = None,
             timeout: float = FIRST_PLAN_TIMEOUT, waypoints: Sequence[Pose] = ()) -> tuple[dict[str, Any], int]:
        """Start walking through ``waypoints`` to ``goal``; returns once step control took the first plan (the
        planner-result-like dict and the walk id), or with the reason when navigation ended without one."""
        self.stop()
        first = threading.Event()
        got: dict[str, Any] = {}

        def on_executed(plan: StepPlan, stats: dict[str, Any], reply: dict[str, Any]) -> None:
            result = {"ok": True, "plan": plan.to_dict(), "stats": stats}
            if first.is_set():
                self.on_plan(result)
                return
            got.update(result=result, walk_id=int(reply.get("walk_id", -1)))
            try:
                (first_plan or self.on_plan)(result)
            finally:
                first.set()

        stop = threading.Event()

        def run() -> None:
            link = ZenohNavigationLink(self.client.session, self.client.ns)
            try:
                rep = Navigator(PublishingLink(link, on_executed), self.settings,
                                say=lambda m: log.info("ros2: %s", m)).walk_to(goal, stop, waypoints)
                self.last_report = rep
                got.setdefault("report", rep)
            except Exception as e:  # reported as the goal's failure, never a dead worker
                log.exception("ros2: navigation failed")
                got.setdefault("error", str(e))
            finally:
                link.close()
                first.set()

        thread = threading.Thread(target=run, name="ros2-navigation", daemon=True)
        with self._lock:
            self._stop, self._thread = stop, thread
        thread.start()
        first.wait(timeout)
        if "result" in got:
            return got["result"], got["walk_id"]
        rep = got.get("report")
        why = got.get("error") or (rep.message if rep is not None else f"no plan reached step control in {timeout:.0f} s")
        return {"ok": False, "status": "NO_SOLUTION", "message": why}, -1
