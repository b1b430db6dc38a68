"""Navigation: walk to a goal the sensor cannot see yet, continuously, with every replan stitched in.

The loop (DESIGN section 16), as pure logic over a small ``NavigationLink`` (the service calls; the Zenoh one is
``common.walking.zenoh_link``), so it runs the same under the CLI, the demo, the ROS 2 gateway and tests:

- plan to the farthest stance on the line to the goal that the planner's own goal check accepts now;
- while walking, whenever the map grew, replan from a pivot step that is not sent yet, chosen so the time until
  it is sent covers the replan (its budget is that time less a margin); the replan starts from the pivot stance
  with the other leg moving first, is checked with the rule step control applies (``stitch_steps`` with the
  plan's reachability model) and is sent as an update, stitched at the pivot;
- a replan that runs out of time hands over the best plan found so far (the planner's partial plan);
- the queue never runs dry while a replan is pending: when no unsent step leaves time enough, the walk is
  paused before its last step (the robot stands, one walk), the replan is stitched and the walk resumed; the
  wait is reported;
- once the plan ends at the goal no more replans are made (counted as skipped).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, Step, StepPlan, other_leg
from common.walking.reachability import ReachabilityModel
from common.walking.stitching import StitchError, stitch_steps

ENDED = ("FINISHED", "FAILED")
#: Most stretches of accepted stances one plan tries, farthest first, when the planner finds the farther cut off.
MAX_TARGETS = 4
#: Errors a service restart causes and a retry cures.
RETRYABLE = (ErrorCode.TIMEOUT, ErrorCode.BUSY, ErrorCode.INVALID_TERRAIN_MODEL)


@dataclass
class NavigationSettings:
    """How the loop plans and replans (defaults suit the shipped robots and the simulated controller)."""

    goal_tolerance: float = 0.05      # m: the walk reached the goal when the feet centre is this close
    spacing: float = 0.1              # m between candidate goals on the line to the goal
    min_advance: float = 0.3          # m: a candidate nearer than this to the stance is no progress
    min_gain: float = 0.2             # m: a replan that gets no nearer than this to the goal than the plan is skipped
    first_budget: float = 2.0         # s: the first plan (the robot stands)
    max_budget: float = 1.0           # s: most a replan may take
    min_budget: float = 0.25          # s: least a replan gets (a new map version costs the planner ~0.1 s to prepare)
    margin: float = 0.15              # s: kept between a replan's deadline and the pivot step being sent
    standing_budget: float = 1.0      # s: a replan while the robot waits standing
    max_wait: float = 30.0            # s: how long to stand waiting for the map before ending the walk short
    timeout: float = 900.0            # s: the whole navigation
    mode: str = "3d"
    max_walks: int = 4                # walks started (a walk that ended short is followed by a new one)


@dataclass
class PlanOutcome:
    """A plan answer: the plan (a partial one on TIMEOUT, when the planner found one) or the error."""

    plan: StepPlan | None
    code: str = ""
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    partial: bool = False
    round_trip_s: float = 0.0


class NavigationLink(Protocol):
    """What the loop needs from the services (a Zenoh implementation, or an in-process one for tests)."""

    def feet(self) -> Feet: ...

    def feedback(self, timeout: float) -> dict[str, Any] | None:
        """The next step_control feedback (None when none came within ``timeout``)."""

    def map_version(self) -> int: ...

    def check_goals(self, start: Feet, goals: list[Pose], mode: str) -> list[tuple[bool, str]]: ...

    def plan(self, start: Feet, goal: Pose, first_leg: str, budget: float, first_solution_only: bool,
             mode: str) -> PlanOutcome: ...

    def reachability(self, plan: StepPlan) -> ReachabilityModel: ...

    def execute(self, plan: StepPlan, mode: str) -> dict[str, Any]: ...

    def command(self, command: str) -> dict[str, Any]: ...

    def report(self, progress: dict[str, Any]) -> None: ...


#: the fields of a navigation's progress (``NavigationReport.progress``), which step control repeats in its feedback
PROGRESS_FIELDS = ("state", "goal", "distance_to_go_m", "replans", "stitched", "refused", "failed", "skipped", "walks",
                   "waits", "wait_s", "message")


@dataclass
class NavigationReport:
    """What a navigation did: the counts the feedback and the CLI show, and how it ended."""

    goal: list[float]
    state: str = "PLANNING"           # PLANNING, WALKING, WAITING, REACHED, FAILED, STOPPED
    message: str = ""
    reached: bool = False
    goal_error_m: float | None = None
    distance_to_go_m: float | None = None
    replans: int = 0                  # replans asked for while walking
    stitched: int = 0
    refused: int = 0                  # refused by step control
    failed: int = 0                   # no plan, a plan our own stitch check refused, or one that came too late
    skipped: int = 0                  # the plan already ends at the goal
    walks: int = 0
    waits: int = 0
    wait_s: float = 0.0
    max_wait_s: float = 0.0
    replan_ms: list[float] = field(default_factory=list)
    partial_plans: int = 0
    walk_id: int = -1
    duration_s: float = 0.0
    events: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["events"] = d["events"][-20:]
        return d

    def progress(self) -> dict[str, Any]:
        """The short form for ``step_control/feedback`` and the CLI line."""
        return {k: getattr(self, k) for k in PROGRESS_FIELDS}

    def line(self) -> str:
        togo = f"{self.distance_to_go_m:.2f} m to go" if self.distance_to_go_m is not None else "distance unknown"
        return (f"{self.state.lower()}: {togo}; replans {self.replans} (stitched {self.stitched}, refused "
                f"{self.refused}, failed {self.failed}, skipped {self.skipped}); waits {self.waits} "
                f"({self.wait_s:.2f} s)")


def distance(a: Pose, b: Pose) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def candidates(origin: Pose, goal: Pose, spacing: float, min_advance: float) -> list[Pose]:
    """Stances on the line from ``origin`` to ``goal``, the goal first, every ``spacing`` back to ``min_advance``
    ahead of the origin (all with the goal's yaw)."""
    d = distance(origin, goal)
    if d <= min_advance:
        return [goal]
    out = [goal]
    k = 1
    while d - k * spacing >= min_advance - 1e-9:
        f = (d - k * spacing) / d
        out.append(Pose.from_xyz_rpy(origin.x + f * (goal.x - origin.x), origin.y + f * (goal.y - origin.y),
                                     goal.z, yaw=goal.yaw))
        k += 1
    return out


def stance_after(steps: dict[int, Step], index: int, start: Feet) -> Feet:
    """Both feet once step ``index`` is done (the other foot from the latest earlier step of that leg)."""
    pivot = steps[index].foot
    other = None
    for i in range(index - 1, min(steps) - 1, -1):
        if i in steps and steps[i].foot.leg != pivot.leg:
            other = steps[i].foot
            break
    if other is None:
        other = start[other_leg(pivot.leg)]
    return Feet(pivot, other) if pivot.leg == "left" else Feet(other, pivot)


class WalkClock:
    """When each queued step will be sent, from the feedback: the in-flight step's start and the observed pace
    (real step time / planned step_duration, which a simulated controller scales by its speed factor)."""

    def __init__(self, initial_ratio: float = 0.5):
        self.ratio = initial_ratio
        self.samples = 0
        self.flight: tuple[int, float] | None = None  # (index, time it was seen sent)
        self._performed: tuple[int, float] | None = None

    def observe(self, fb: dict[str, Any], steps: dict[int, Step], now: float) -> None:
        last_sent = int(fb.get("first_changeable", 0)) - 1
        done = int(fb.get("last_performed", -1))
        if last_sent > done and (self.flight is None or self.flight[0] != done + 1):
            self.flight = (done + 1, now)
        if self._performed is not None and done > self._performed[0] and done in steps:
            period = (now - self._performed[1]) / max(done - self._performed[0], 1)
            nominal = max(steps[done].step_duration, 1e-3)
            sample = min(max(period / nominal, 0.02), 5.0)
            self.ratio = sample if self.samples == 0 else 0.5 * self.ratio + 0.5 * sample
            self.samples += 1
        if self._performed is None or done != self._performed[0]:
            self._performed = (done, now)

    def restart(self) -> None:
        """The robot stood still: the next step period says nothing about the pace."""
        self._performed = None

    def duration(self, step: Step) -> float:
        return step.step_duration * self.ratio

    def until_sent(self, index: int, fb: dict[str, Any], steps: dict[int, Step], now: float) -> float:
        """Seconds until step ``index`` (not sent yet) is sent (lookahead 1: when the step before it is done)."""
        if fb.get("state") == "PAUSED" or fb.get("pause_requested"):
            return math.inf
        fc = int(fb.get("first_changeable", 0))
        done = int(fb.get("last_performed", -1))
        if index < fc:
            return -1.0
        t = 0.0
        if fc - 1 > done and self.flight is not None and self.flight[0] == fc - 1 and fc - 1 in steps:
            t = max(0.0, self.flight[1] + self.duration(steps[fc - 1]) - now)
        for i in range(fc, index):
            if i in steps:
                t += self.duration(steps[i])
        return t


class _Pending:
    """A replan running on its own thread, so the loop keeps watching the walk meanwhile."""

    def __init__(self, pivot: int, budget: float):
        self.pivot = pivot
        self.budget = budget
        self.result: Any = None
        self.error: str | None = None
        self._done = threading.Event()

    def start(self, work: Callable[[], Any]) -> None:
        def run() -> None:
            try:
                self.result = work()
            except ServiceError as e:
                self.error = f"{e.code.value} {e.message}"
            except Exception as e:  # a replan that breaks must not end the walk: it is reported, the walk goes on
                self.error = f"{type(e).__name__}: {e}"
            finally:
                self._done.set()
        threading.Thread(target=run, name="navigation-replan", daemon=True).start()

    def done(self) -> bool:
        return self._done.is_set()


class Navigator:
    """Walks the robot to a goal through a NavigationLink; ``walk_to`` blocks until the walk ends."""

    def __init__(self, link: NavigationLink, settings: NavigationSettings | None = None,
                 say: Callable[[str], None] | None = None,
                 on_progress: Callable[[NavigationReport], None] | None = None):
        self.link = link
        self.cfg = settings or NavigationSettings()
        self.say = say or (lambda _m: None)
        self.on_progress = on_progress
        self.steps: dict[int, Step] = {}
        self.start: Feet | None = None
        self.plan_goal: Pose | None = None
        self.plan_final = False
        self.clock = WalkClock()
        self.fb: dict[str, Any] = {}
        self._tried_version = -2
        self._paused_by_us = False
        self._wait_started: float | None = None
        self._skipped_version = -2
        self._pending: _Pending | None = None
        self._gave_up = False
        self._check_s: list[float] = []      # recent goal-check round trips
        self._overhead_s: list[float] = []   # recent plan round trips less their planning time
        self._planning_s: list[float] = []   # recent planning times

    # ------------------------------------------------------------------ helpers

    def _event(self, rep: NavigationReport, text: str) -> None:
        rep.message = text
        rep.events.append(text)
        if len(rep.events) > 200:
            del rep.events[:100]
        self.say(text)
        self._publish(rep)

    def _publish(self, rep: NavigationReport) -> None:
        try:
            self.link.report(rep.progress())
        except Exception:  # progress is best effort; the walk goes on without it
            pass
        if self.on_progress is not None:
            self.on_progress(rep)

    def _targets(self, stance: Feet, final: Pose) -> list[tuple[Pose, bool]]:
        """One candidate per stretch of accepted stances on the line to the goal, farthest stretch first (its
        farthest stance, and whether it is the goal). A stretch ends where the goal check refuses a stance (an
        obstacle, unmapped ground): when the planner finds a stance cut off, the stances right behind it are
        too, and the next stretch nearer is the one to try."""
        cands = candidates(stance.center(), final, self.cfg.spacing, self.cfg.min_advance)
        verdicts = self.link.check_goals(stance, cands, self.cfg.mode)
        out: list[tuple[Pose, bool]] = []
        prev_ok = False
        for i, (ok, _why) in enumerate(verdicts):
            if ok and not prev_ok:
                out.append((cands[i], i == 0))
            prev_ok = ok
        return out

    def _feet(self, fallback: Feet | None) -> Feet:
        """The robot's feet, waiting out a step_control restart (the fallback, if any, after that)."""
        for _ in range(6):
            try:
                return self.link.feet()
            except ServiceError:
                if fallback is not None:
                    return fallback
        return self.link.feet()

    # ------------------------------------------------------------------ the loop

    def walk_to(self, goal: Pose, stop: threading.Event | None = None) -> NavigationReport:
        """Walk until the feet centre is within ``goal_tolerance`` of ``goal`` (or it cannot, or ``stop`` is set)."""
        stop = stop or threading.Event()
        rep = NavigationReport(goal=[goal.x, goal.y, goal.yaw])
        t0 = time.monotonic()
        deadline = t0 + self.cfg.timeout
        try:
            while not stop.is_set() and time.monotonic() < deadline:
                feet = self._feet(None)
                rep.distance_to_go_m = distance(feet.center(), goal)
                if rep.distance_to_go_m <= self.cfg.goal_tolerance:
                    break
                if rep.walks >= self.cfg.max_walks:
                    self._event(rep, f"gave up after {rep.walks} walks")
                    break
                if not self._start_walk(feet, goal, rep, stop, deadline):
                    break
                self._follow(goal, rep, stop, deadline)
                if self.fb.get("state") == "FAILED" or self.fb.get("stopped"):
                    break
        finally:
            try:
                feet = self.link.feet()
            except ServiceError:
                feet = None
            rep.goal_error_m = distance(feet.center(), goal) if feet is not None else None
            rep.distance_to_go_m = rep.goal_error_m
            rep.reached = rep.goal_error_m is not None and rep.goal_error_m <= self.cfg.goal_tolerance
            rep.duration_s = time.monotonic() - t0
            if stop.is_set():
                rep.state = "STOPPED"
            elif rep.reached:
                rep.state = "REACHED"
            else:
                rep.state = "FAILED"
            err = f"{rep.goal_error_m:.3f} m" if rep.goal_error_m is not None else "unknown distance"
            self._event(rep, f"navigation {rep.state.lower()}: {err} from the goal after "
                             f"{rep.walks} walk(s), {rep.stitched} replan(s) stitched")
        return rep

    def _start_walk(self, feet: Feet, goal: Pose, rep: NavigationReport, stop: threading.Event,
                    deadline: float) -> bool:
        """Plan from the standing robot to the farthest accepted stance and start the walk; False if it cannot."""
        rep.state = "PLANNING"
        wait_until = time.monotonic() + self.cfg.max_wait
        last_failure = ""
        while not stop.is_set() and time.monotonic() < min(deadline, wait_until):
            chosen = None
            for cand in self._targets(feet, goal)[:MAX_TARGETS]:
                out = self.link.plan(feet, cand[0], "auto", self.cfg.first_budget, False, self.cfg.mode)
                if out.plan is not None and out.plan.steps:
                    chosen = cand, out.plan
                    break
                failure = f"planning to ({cand[0].x:.2f}, {cand[0].y:.2f}) failed: {out.code} {out.message}"
                if failure != last_failure:  # a retry that fails the same way is not news
                    self._event(rep, failure)
                last_failure = failure
            if chosen is None:
                self._publish(rep)
                stop.wait(0.5)
                continue
            (target, final), plan = chosen
            partial = bool(plan.data.get("partial"))
            if partial:  # the planner's best so far when its time ran out: walk it, replan from it
                target, final = self._end_pose(plan), False
            try:
                reply = self.link.execute(plan, "new")
            except ServiceError as e:
                self._event(rep, f"step control refused the plan: {e.message} ({e.code.value})")
                if e.code in RETRYABLE:
                    stop.wait(0.5)
                    feet = self._feet(feet)
                    continue
                return False
            self.steps = {s.index: s.copy() for s in plan.steps}
            self.start = plan.start.copy() if plan.start is not None else feet.copy()
            self.plan_goal, self.plan_final = target, final
            self._gave_up = False
            self._paused_by_us = False
            self._pending = None  # a replan of the last walk still running is of no use to this one
            self.clock = WalkClock(self.clock.ratio)
            self.fb = dict(reply.get("feedback") or {})
            rep.walk_id = int(reply.get("walk_id", -1))
            rep.walks += 1
            rep.state = "WALKING"
            self._event(rep, f"walking: walk {rep.walk_id}, {len(plan.steps)} steps to ({target.x:.2f}, "
                             f"{target.y:.2f})" + (" (a partial plan)" if partial else "")
                             + (" (the goal)" if final else f", {distance(target, goal):.2f} m short of the goal"))
            return True
        if last_failure:
            self._event(rep, f"no plan from here to a stance ahead within {self.cfg.max_wait:g} s (last: "
                             f"{last_failure})")
        else:
            self._event(rep, "no stance ahead on mapped ground that the planner accepts as a goal")
        return False

    def _follow(self, goal: Pose, rep: NavigationReport, stop: threading.Event, deadline: float) -> None:
        """Follow the walk to its end, replanning and stitching on the way."""
        last_pub = 0.0
        while not stop.is_set() and time.monotonic() < deadline:
            fb = self.link.feedback(0.05)
            now = time.monotonic()
            if fb is not None:
                if int(fb.get("walk_id", -1)) != rep.walk_id:
                    continue
                self.fb = fb
                self.clock.observe(fb, self.steps, now)
            fb = self.fb
            if fb.get("state") in ENDED:
                self._end_wait(rep, now)
                self._event(rep, f"walk {rep.walk_id} {fb.get('state')} after step {fb.get('last_performed')}: "
                                 f"{fb.get('message', '')}")
                return
            if fb.get("state") == "PAUSED" and fb.get("recovered"):
                self._event(rep, "step control came back from its journal paused mid-walk: resuming")
                self._paused_by_us = True
                self._resume(rep, now)
                self.fb = dict(fb, recovered=False)
                continue
            if fb.get("state") == "PAUSED" and self._paused_by_us and self._wait_started is None:
                self._wait_started = now
                rep.waits += 1
                rep.state = "WAITING"
                self._event(rep, f"waiting standing after step {fb.get('last_performed')} for a replan")
            if self._wait_started is not None and now - self._wait_started > self.cfg.max_wait:
                self._event(rep, f"no replan for {self.cfg.max_wait:g} s: the walk ends at its last step")
                self._gave_up = True
                self._resume(rep, now)
            else:
                self._maybe_replan(goal, rep, now)
            if now - last_pub > 0.5:
                done = int(fb.get("last_performed", -1))
                if done in self.steps and self.start is not None:
                    rep.distance_to_go_m = distance(stance_after(self.steps, done, self.start).center(), goal)
                self._publish(rep)
                last_pub = now

    def _end_wait(self, rep: NavigationReport, now: float) -> None:
        if self._wait_started is not None:
            w = now - self._wait_started
            rep.wait_s += w
            rep.max_wait_s = max(rep.max_wait_s, w)
            self._wait_started = None

    def _resume(self, rep: NavigationReport, now: float) -> None:
        if not self._paused_by_us:
            return
        self._paused_by_us = False
        try:
            self.link.command("resume")
        except ServiceError as e:
            self._event(rep, f"resume refused: {e.message}")
        self._end_wait(rep, now)
        self.clock.restart()
        rep.state = "WALKING"

    def _pause(self, rep: NavigationReport, before: int) -> None:
        if self._paused_by_us:
            return
        try:
            self.link.command("pause")
            self._paused_by_us = True
            self._event(rep, f"pausing before step {before}: the replan must come before the queue runs dry")
        except ServiceError as e:
            self._event(rep, f"pause refused: {e.message}")

    def _expected(self, which: list[float], default: float) -> float:
        return max(which[-5:]) if which else default

    def _choose_pivot(self, fb: dict[str, Any], now: float) -> tuple[int | None, float]:
        """The first unsent step whose send time leaves room for a replan (the goal check, the request's own
        overhead and at least ``min_budget`` of planning, as the last few replans took), and that time."""
        fc = int(fb.get("first_changeable", 0))
        last = max(self.steps)
        need = (self._expected(self._check_s, 0.05) + self._expected(self._overhead_s, 0.1)
                + max(self.cfg.min_budget, self._expected(self._planning_s, self.cfg.min_budget)) + self.cfg.margin)
        for i in range(fc, last + 1):
            if i not in self.steps:
                continue
            t = self.clock.until_sent(i, fb, self.steps, now)
            if t >= need:
                return i, t
        return None, 0.0

    def _maybe_replan(self, goal: Pose, rep: NavigationReport, now: float) -> None:
        """Start a replan when the map grew (or the queue runs low), or look after the one running."""
        fb = self.fb
        if not self.steps or fb.get("state") not in ("ACTIVE", "PAUSED"):
            return
        if self._pending is not None:
            self._tend_pending(rep, now)
            return
        version = self.link.map_version()
        if self.plan_final:
            done = int(fb.get("last_performed", -1))
            if version != self._tried_version and done != self._skipped_version:
                self._skipped_version = done  # one skipped replan per step walked on a grown map
                rep.skipped += 1
            if self._paused_by_us:
                self._resume(rep, now)
            return
        if self._gave_up:
            return
        fc = int(fb.get("first_changeable", 0))
        last = max(self.steps)
        if fc > last:
            return  # every step is sent: this walk ends at its last step
        pivot, t_sent = self._choose_pivot(fb, now)
        if version == self._tried_version:
            # this map gave no replan: walk on as far as the queue goes, then stand before the last step until
            # the map grows (a replan can still be stitched at it)
            self._hold_before(rep, last, fb, now)
            return
        self._tried_version = version
        if pivot is None:  # no unsent step leaves a replan time enough: the last one, and stand before it if need be
            pivot, t_sent = last, self.clock.until_sent(last, fb, self.steps, now)
        if math.isinf(t_sent):
            budget = self.cfg.standing_budget
        else:
            left = t_sent - self.cfg.margin - self._expected(self._overhead_s, 0.1) - self._expected(self._check_s, 0.05)
            budget = min(self.cfg.max_budget, left)
        budget = max(budget, self.cfg.min_budget)
        assert self.start is not None
        stance = stance_after(self.steps, pivot, self.start)
        first_leg = other_leg(self.steps[pivot].foot.leg)
        plan_goal = self.plan_goal
        cfg = self.cfg

        def work() -> tuple[Pose, bool, PlanOutcome] | None:
            """The farthest accepted stance the planner connects to (a goal it finds cut off by unmapped or
            impassable ground gives way to the next nearer one, while the budget lasts)."""
            t_check = time.monotonic()
            found = self._targets(stance, goal)
            self._check_s = (self._check_s + [time.monotonic() - t_check])[-10:]
            out = None
            for k, (target, final) in enumerate(found[:MAX_TARGETS]):
                if not final and plan_goal is not None and \
                        distance(target, goal) > distance(plan_goal, goal) - cfg.min_gain:
                    break
                spent = time.monotonic() - t_check
                left = budget if math.isinf(t_sent) else budget - spent
                if k > 0 and left < cfg.min_budget:
                    break
                out = self.link.plan(stance, target, first_leg, max(left, cfg.min_budget), True, cfg.mode)
                if out.plan is not None or out.code != ErrorCode.NO_SOLUTION.value:
                    return target, final, out
            return (target, final, out) if out is not None else None

        self._pending = _Pending(pivot, budget)
        self._pending.start(work)

    def _hold_before(self, rep: NavigationReport, index: int, fb: dict[str, Any], now: float) -> None:
        """Pause the walk before step ``index`` is sent, when it would be sent within the margin."""
        if self._paused_by_us or fb.get("state") == "PAUSED":
            return
        if 0 <= self.clock.until_sent(index, fb, self.steps, now) <= self.cfg.margin:
            self._pause(rep, index)

    def _tend_pending(self, rep: NavigationReport, now: float) -> None:
        """While a replan runs, keep its pivot from being sent (pause just before); when it is done, stitch it."""
        pend = self._pending
        assert pend is not None
        if not pend.done():
            self._hold_before(rep, pend.pivot, self.fb, now)
            return
        self._pending = None
        if pend.error is not None:
            rep.failed += 1
            self._event(rep, f"replan from step {pend.pivot} failed: {pend.error}")
            return
        if pend.result is None:  # no farther stance accepted yet: nothing asked of the planner
            return
        target, final, out = pend.result
        pivot = pend.pivot
        rep.replans += 1
        rep.replan_ms.append(1000.0 * out.round_trip_s)
        planning = float(out.stats.get("planning_time") or 0.0)
        if planning > 0:
            self._planning_s = (self._planning_s + [planning])[-10:]
            self._overhead_s = (self._overhead_s + [max(out.round_trip_s - planning, 0.0)])[-10:]
        if out.plan is None or not out.plan.steps:
            rep.failed += 1
            self._event(rep, f"replan from step {pivot} failed: {out.code} {out.message}")
            return
        if out.partial:
            rep.partial_plans += 1
        new = self._renumbered(out.plan, pivot)
        latest = self.link.feedback(0.0)
        if latest is not None and int(latest.get("walk_id", -1)) == rep.walk_id:
            self.fb = latest
        if int(self.fb.get("first_changeable", 0)) > pivot or self.fb.get("state") in ENDED:
            rep.failed += 1
            self._event(rep, f"the replan came late: step {pivot} was sent (budget {1000 * pend.budget:.0f} ms, "
                             f"round trip {1000 * out.round_trip_s:.0f} ms, planning {1000 * planning:.0f} ms)")
            return
        try:
            reach = self.link.reachability(new)
            merged = stitch_steps(self.steps, new.steps, pivot, reach)
        except (StitchError, ServiceError) as e:
            rep.failed += 1
            self._event(rep, f"the replan does not pass step control's check: {e.message}")
            return
        try:
            reply = self.link.execute(new, "update")
        except ServiceError as e:
            if e.code in RETRYABLE:  # no answer (a restart): not a refusal
                rep.failed += 1
                self._event(rep, f"step control did not take the replan: {e.message} ({e.code.value})")
            else:
                rep.refused += 1
                self._event(rep, f"step control refused the replan: {e.message} ({e.code.value})")
            return
        self.steps = {s.index: s for s in merged.steps}
        self.plan_goal, self.plan_final = (target if not out.partial else self._end_pose(new)), \
            (final and not out.partial)
        rep.stitched += 1
        self._event(rep, f"stitched a new plan at step {reply.get('pivot', pivot)} ({len(out.plan.steps)} steps, "
                         f"{1000 * out.round_trip_s:.0f} ms{', partial' if out.partial else ''}) towards "
                         f"({target.x:.2f}, {target.y:.2f})" + (" (the goal)" if final and not out.partial else ""))
        if self._paused_by_us:
            self._resume(rep, time.monotonic())

    @staticmethod
    def _end_pose(plan: StepPlan) -> Pose:
        a, b = plan.steps[-1].foot.pose, plan.steps[-2].foot.pose if len(plan.steps) > 1 else plan.steps[-1].foot.pose
        return Pose.from_xyz_rpy(0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.0, yaw=a.yaw)

    def _renumbered(self, plan: StepPlan, pivot: int) -> StepPlan:
        """The replan as an update: the queued pivot step, then the new steps numbered after it."""
        out = StepPlan.from_dict(plan.to_dict())
        steps = [self.steps[pivot].copy()]
        for i, s in enumerate(plan.steps):
            s = s.copy()
            s.index = pivot + 1 + i
            steps.append(s)
        out.steps = steps
        out.start = self.start.copy() if self.start is not None else None
        return out


def error_outcome(e: ServiceError, t: float, result: dict[str, Any] | None = None) -> PlanOutcome:
    """A PlanOutcome for an error reply, keeping a partial plan the planner handed over with it."""
    plan = None
    partial = False
    if result and result.get("plan") and e.code in (ErrorCode.TIMEOUT, ErrorCode.CANCELLED):
        plan = StepPlan.from_dict(result["plan"])
        partial = True
        if len(plan.steps) < 1:
            plan = None
    return PlanOutcome(plan, e.code.value, e.message, (result or {}).get("stats", {}), partial, t)
