"""Walking a ROS goal with the live loop's navigation library (``common/walking/navigation.py``), from start to the
robot standing still.

The gateway plans nothing itself: a goal starts a ``Navigator`` (farthest accepted stance on mapped ground, replans
stitched in while walking). ``GoalWalker.start`` returns a ``Walk``: its plans (each one step control took goes to
``on_plan``, so RViz sees the path the robot really walks), its progress, and how it ended. One walk at a time: a
new one, a cancel and the gateway's close stop the running walk through step control (``stop``: the step in flight
lands, then the walk ends FINISHED with ``stopped``), and once stopping began no plan of that walk reaches step
control any more.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, Step, StepPlan
from common.runtime.client import FootstepClient
from common.runtime.teardown import release_all
from common.walking.navigation import NavigationReport, NavigationSettings, Navigator, PlanOutcome
from common.walking.zenoh_link import ZenohNavigationLink

log = logging.getLogger("footstep.ros2")
#: how long a goal waits for its first plan to reach step control before the gateway answers without it
FIRST_PLAN_TIMEOUT = 30.0
#: how long a stopped navigation may take to return
STOP_JOIN = 3.0
#: longest wait for step control to report the robot standing after a stop (a step in flight lands first)
STANDING_TIMEOUT = 10.0
#: step control's states in which the robot walks (or stands paused inside a walk)
WALKING = ("ACTIVE", "PAUSED")
#: why a walk was stopped from outside: a cancel, a newer walk, the gateway closing
CANCELED, PREEMPTED, CLOSED = "CANCELED", "PREEMPTED", "CLOSED"


@dataclass
class WalkOutcome:
    """How a walk ended: REACHED (the robot stands at the goal), FAILED, or why it was stopped (CANCELED, PREEMPTED,
    CLOSED); ``code`` names the failure (NO_PLAN, UNREACHABLE, WALK_FAILED, TIMEOUT, INTERNAL)."""

    state: str
    message: str = ""
    code: str = ""
    result: dict[str, Any] = field(default_factory=dict)  # the last plan step control took, planner-result-like
    walk_id: int = -1
    report: NavigationReport | None = None
    standing_at: float | None = None  # monotonic: step control reported the robot standing (FINISHED or FAILED)

    @property
    def reached(self) -> bool:
        return self.state == "REACHED"


class StepControlView:
    """The latest step_control feedback and robot feet of a namespace, and a wait for the robot to stand."""

    def __init__(self, session: zenoh.Session, ns: str):
        self._cv = threading.Condition()
        self.fb: dict[str, Any] = {}
        self.fb_at = 0.0
        self.feet: Feet | None = None
        self._subs = [session.declare_subscriber(f"{ns}/step_control/feedback", self._on_feedback),
                      session.declare_subscriber(f"{ns}/robot/feet", self._on_feet)]

    @staticmethod
    def _decode(s: zenoh.Sample) -> Any:
        return codec.decode(s.payload.to_bytes(), str(s.encoding))[0]

    def _on_feedback(self, s: zenoh.Sample) -> None:
        try:
            fb = self._decode(s)
        except codec.DecodeError:
            return
        if isinstance(fb, dict):
            with self._cv:
                if int(fb.get("seq", 0)) >= int(self.fb.get("seq", 0)) or fb.get("walk_id") != self.fb.get("walk_id"):
                    self.fb, self.fb_at = fb, time.monotonic()
                    self._cv.notify_all()

    def _on_feet(self, s: zenoh.Sample) -> None:
        try:
            obj = self._decode(s)
            feet = Feet.from_dict(obj.get("feet", obj))
        except (codec.DecodeError, KeyError, TypeError, ValueError, AttributeError):
            return
        with self._cv:
            self.feet = feet

    def wait_standing(self, after_seq: int, timeout: float) -> float | None:
        """When (monotonic) feedback newer than ``after_seq`` first said no walk runs; None if none did in time."""
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                fb = self.fb
                if int(fb.get("seq", -1)) >= after_seq and fb.get("state") not in WALKING and fb:
                    return self.fb_at
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)

    def close(self) -> None:
        release_all(self._subs)


class GatedLink:
    """The navigation link of one walk: tells the walk of every plan step control took, and once the walk is
    stopping refuses to send step control another plan or a resume."""

    def __init__(self, link: ZenohNavigationLink, walk: Walk):
        self._link = link
        self._walk = walk
        self._last_stats: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)

    def plan(self, *args: Any, **kwargs: Any) -> PlanOutcome:
        out = self._link.plan(*args, **kwargs)
        self._last_stats = dict(out.stats)
        return out

    def execute(self, plan: StepPlan, mode: str) -> dict[str, Any]:
        with self._walk.gate:
            if self._walk.stopping.is_set():
                raise ServiceError(ErrorCode.CANCELLED, f"the walk is being stopped ({self._walk.stop_reason})")
            reply = self._link.execute(plan, mode)
            self._walk.took(reply)  # before the gate opens: a stop that follows knows there is a walk to stop
        self._walk.executed(plan, self._last_stats, reply)
        return reply

    def command(self, command: str) -> dict[str, Any]:
        with self._walk.gate:
            if command == "resume" and self._walk.stopping.is_set():
                raise ServiceError(ErrorCode.CANCELLED, f"the walk is being stopped ({self._walk.stop_reason})")
            return self._link.command(command)


class Walk:
    """One navigation the gateway started: its thread, the plans step control took, its progress and its end."""

    def __init__(self, walker: GoalWalker, goal: Pose, waypoints: Sequence[Pose],
                 on_plan: Callable[[dict[str, Any]], None]):
        self.walker, self.goal, self.waypoints, self.on_plan = walker, goal, list(waypoints), on_plan
        self.gate = threading.Lock()
        self.stopping = threading.Event()
        self.stop_reason = ""
        self.first = threading.Event()
        self.done = threading.Event()
        self.started = time.monotonic()
        self.plans = 0
        self.walk_ids: list[int] = []
        self.first_result: dict[str, Any] = {}
        self.last_result: dict[str, Any] = {}
        self.report: NavigationReport | None = None
        self.navigator: Navigator | None = None
        self.outcome: WalkOutcome | None = None
        self._link: ZenohNavigationLink | None = None
        self._thread = threading.Thread(target=self._run, name="ros2-navigation", daemon=True)

    # ------------------------------------------------------------ the navigation thread

    def begin(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        w = self.walker
        link = ZenohNavigationLink(w.client.session, w.client.ns)
        self._link = link
        outcome: WalkOutcome
        try:
            nav = Navigator(GatedLink(link, self), w.settings, say=lambda m: log.info("ros2: %s", m),
                            on_progress=self._progress)
            self.navigator = nav
            rep = nav.walk_to(self.goal, self.stopping, self.waypoints)
            self.report = rep
            outcome = self._judge(rep)
        except Exception as e:  # reported as the goal's failure, never a dead worker
            log.exception("ros2: navigation failed")
            outcome = WalkOutcome(self.stop_reason or "FAILED", f"navigation failed: {type(e).__name__}: {e}",
                                  "INTERNAL")
        finally:
            link.close()
        outcome.result = self.last_result
        outcome.walk_id = self.walk_id
        outcome.report = self.report
        self.outcome = outcome
        w.last_report = self.report
        self.done.set()
        self.first.set()

    def _judge(self, rep: NavigationReport) -> WalkOutcome:
        if self.stop_reason:
            return WalkOutcome(self.stop_reason, f"{self.stop_reason.lower()} {rep.goal_error_m or 0:.2f} m from the "
                                                 "goal", self.stop_reason)
        fb = self.walker.view.fb
        if rep.reached:
            if self.walk_ids and fb.get("state") in WALKING:  # the feet are there; the walk itself must end too
                at = self.walker.view.wait_standing(int(fb.get("seq", 0)), STANDING_TIMEOUT)
            else:
                at = self.walker.view.fb_at if self.walk_ids else time.monotonic()
            return WalkOutcome("REACHED", rep.message, standing_at=at)
        if rep.unreachable:
            code = "UNREACHABLE"
        elif fb.get("state") == "FAILED" and self.walk_ids and fb.get("walk_id") == self.walk_id:
            code = "WALK_FAILED"
        elif rep.duration_s >= (self.walker.settings or NavigationSettings()).timeout:
            code = "TIMEOUT"
        else:
            code = "NO_PLAN" if not self.walk_ids else "WALK_FAILED"
        why = next((e for e in reversed(rep.events[:-1]) if e), rep.message)
        return WalkOutcome("FAILED", f"{rep.message}; {why}" if why != rep.message else rep.message, code)

    def _progress(self, rep: NavigationReport) -> None:
        self.report = rep

    def took(self, reply: dict[str, Any]) -> None:
        """Step control took a plan of this walk: note the walk it runs in (called under ``gate``)."""
        wid = int(reply.get("walk_id", -1))
        if not self.walk_ids or self.walk_ids[-1] != wid:
            self.walk_ids.append(wid)  # -1 (a reply without one) still says a plan reached step control

    def executed(self, plan: StepPlan, stats: dict[str, Any], reply: dict[str, Any]) -> None:
        """A plan step control took (the first of a walk or a stitched replan): kept, and handed to ``on_plan``."""
        result = {"ok": True, "plan": plan.to_dict(), "stats": stats}
        self.plans += 1
        self.last_result = result
        if not self.first_result:
            self.first_result = result
        try:
            self.on_plan(result)
        except Exception:  # publishing to ROS must never break the walk
            log.exception("ros2: publishing a walked plan failed")
        finally:
            self.first.set()

    # ------------------------------------------------------------ from outside

    @property
    def walk_id(self) -> int:
        return next((w for w in reversed(self.walk_ids) if w >= 0), -1)

    def steps(self) -> dict[int, Step]:
        """The walk's steps as step control has them (the first plan with every stitched replan merged in)."""
        nav = self.navigator
        return dict(nav.steps) if nav is not None else {}

    def remaining_time(self) -> float:
        """Seconds of stepping left: the step durations of the steps not performed yet (the one in flight too)."""
        fb = self.walker.view.fb
        if fb.get("walk_id") != self.walk_id:
            done = -1
        else:
            done = int(fb.get("last_performed", -1))
        return float(sum(s.step_duration for i, s in self.steps().items() if i > done))

    def stop(self, reason: str, wait: bool = True, timeout: float = STANDING_TIMEOUT) -> float | None:
        """Stop the navigation and the walk it started (after the step in flight); with ``wait``, until step control
        says the robot stands. Returns when it did (monotonic), or None. A walk already stopping (a preemption or the
        gateway's close came first) is only waited for: its reason stands."""
        with self.gate:
            already = self.stopping.is_set()
            if not already:
                self.stop_reason = reason
                self.stopping.set()
            started_walk = bool(self.walk_ids)
        if already:
            self._thread.join(STOP_JOIN if wait else 0.5)
            return None
        if self._link is not None:
            self._link.cancel_plans()
        at: float | None = None
        if started_walk:
            try:
                reply = self.walker.client.request("step_control/command", {"command": "stop"},
                                                   timeout=3.0 if wait else 1.0)
                fb = reply.get("feedback") or {}
                if fb.get("state") not in WALKING:
                    at = time.monotonic()
                elif wait:
                    at = self.walker.view.wait_standing(int(fb.get("seq", 0)), timeout)
            except ServiceError as e:
                log.info("ros2: stopping walk %d: %s", self.walk_id, e.message)
        self._thread.join(STOP_JOIN if wait else 0.5)
        return at

    def follow(self, cancel: threading.Event, tick: Callable[[], None], period: float, poll: float) -> WalkOutcome | None:
        """Wait for the walk to end as an action goal does: stopped (CANCELED) once ``cancel`` is set, ``tick()``
        every ``period`` s meanwhile (checked every ``poll`` s), then up to STOP_JOIN s for its outcome."""
        last = 0.0
        while not self.done.wait(poll):
            if cancel.is_set():
                self.stop(CANCELED)
                break
            if time.monotonic() - last >= period:
                last = time.monotonic()
                tick()
        self.done.wait(STOP_JOIN)
        return self.outcome

    def wait_first(self, timeout: float) -> bool:
        """Wait until step control took the first plan or the navigation ended; True if a plan was taken."""
        self.first.wait(timeout)
        return self.plans > 0


class GoalWalker:
    """One navigation at a time for the gateway; a new walk stops the one before it (after the step in flight)."""

    def __init__(self, client: FootstepClient, on_plan: Callable[[dict[str, Any]], None],
                 settings: NavigationSettings | None = None):
        self.client = client
        self.on_plan = on_plan
        self.settings = settings
        self.view = StepControlView(client.session, client.ns)
        self._lock = threading.Lock()
        self.current: Walk | None = None
        self.last_report: NavigationReport | None = None

    def start(self, goal: Pose, waypoints: Sequence[Pose] = (),
              on_plan: Callable[[dict[str, Any]], None] | None = None) -> Walk:
        """Stop the running walk (the robot stands first), then start walking through ``waypoints`` to ``goal``."""
        walk = Walk(self, goal, waypoints, on_plan or self.on_plan)
        with self._lock:
            previous, self.current = self.current, walk
        if previous is not None and not previous.done.is_set():
            previous.stop(PREEMPTED)
        walk.begin()
        return walk

    def walk(self, goal: Pose, waypoints: Sequence[Pose] = (),
             on_plan: Callable[[dict[str, Any]], None] | None = None,
             cancel: threading.Event | None = None) -> WalkOutcome:
        """Walk to ``goal`` and return once the robot stands: at the goal, short of it, or stopped by ``cancel``."""
        w = self.start(goal, waypoints, on_plan)
        while not w.done.is_set():
            if cancel is not None and cancel.wait(0.05):
                w.stop(CANCELED)
                break
            w.done.wait(0.05 if cancel is not None else 0.5)
        w.done.wait(STOP_JOIN)
        return w.outcome or WalkOutcome(w.stop_reason or "FAILED", "the navigation did not end", "INTERNAL",
                                        w.last_result, w.walk_id)

    def interrupt_planning(self) -> None:
        """Give up the running walk if no plan of it reached step control yet (a newer goal came)."""
        w = self.current
        if w is not None and not w.done.is_set() and w.plans == 0:
            threading.Thread(target=w.stop, args=(PREEMPTED,), name="ros2-preempt", daemon=True).start()

    def stop(self, reason: str = CLOSED, wait: bool = False) -> None:
        """End the running navigation and the walk it started."""
        with self._lock:
            w = self.current
        if w is not None and not w.done.is_set():
            w.stop(reason, wait=wait)

    def close(self) -> None:
        """Stop what this walker started and let go of its subscriptions."""
        self.stop(CLOSED, wait=False)
        self.view.close()
