"""The replan loop of a walk: the pivot a replan starts from (timed by ``walk_clock.WalkClock``)
and its budget, the replan running on its own thread, and stitching its plan in (DESIGN section 16).

A replan starts from a pivot step not sent yet, chosen so that the time until it is sent covers the replan; it is
checked with the rule step control applies (``stitch_steps``) and sent as an update. While it runs the pivot is
held back (the robot stands before it if need be); once the plan ends at the goal, replans for a grown map are
skipped. Whatever the plan's goal, a held step, a queued step the newest map rejects and a landing off its plan
are replanned for at once (``reanchoring``), from the stance as the feet actually landed; a held step's replan
starts at the step before it (the last performed one, where it landed) and replaces the held step itself.
"""
from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, Step, StepPlan, other_leg
from common.walking.goal_choice import (
    MAX_TARGETS,
    accepted_targets,
    distance,
    end_pose,
    gaining,
    refusal_summary,
    stance_after,
    stance_invalid,
    tries,
)
from common.walking.navigation_link import ENDED, RETRYABLE, PlanOutcome
from common.walking.reanchoring import Urgent, overlay_landings, pivot_step, urgent_replan
from common.walking.replan_holds import ReplanHolds
from common.walking.stitching import StitchError, stitch_steps
from common.walking.walk_report import NavigationReport

if TYPE_CHECKING:
    from common.walking.walk_driver import Navigator


class PendingReplan:
    """A replan running on its own thread, so the loop keeps watching the walk meanwhile: from ``pivot_step`` (as
    it was when the replan started), changing steps from ``first_new`` on (the pivot itself when it was not sent
    yet, else the step after it)."""

    def __init__(self, pivot: int, budget: float, pivot_step: Step, first_new: int, leg: int = 0,
                 landed: bool = False):
        self.pivot = pivot
        self.leg = leg
        self.landed = landed  # the pivot had landed when the replan started: it started from the actual stance
        self.budget = budget
        self.pivot_step = pivot_step
        self.first_new = first_new
        self.result: Any = None
        self.error: str | None = None
        self.rejected: int | None = None  # the queued step the map rejects that this replan goes round, if any
        self.refusals: Counter[str] = Counter()  # the goal check's reasons for the stances it refused
        self.target: Pose | None = None  # where it heads (the goal, or the waypoint a plan from there heads for)
        self._done = threading.Event()

    def start(self, work: Callable[[], Any], on_done: Callable[[], None] | None = None) -> None:
        """Run ``work`` on a thread of its own; ``on_done`` (if given) is called once it is done, so the loop
        stitches its plan at once rather than at its next feedback."""
        def run() -> None:
            try:
                self.result = work()
            except ServiceError as e:
                self.error = f"{e.code.value} {e.message}"
            except Exception as e:  # a replan that breaks must not end the walk: it is reported, the walk goes on
                self.error = f"{type(e).__name__}: {e}"
            finally:
                self._done.set()
                if on_done is not None:
                    on_done()
        threading.Thread(target=run, name="navigation-replan", daemon=True).start()

    def done(self) -> bool:
        return self._done.is_set()

class Replanner(ReplanHolds):
    """Replans the walk a Navigator follows: it reads and updates the navigator's queued steps, plan goal and
    feedback, and keeps what the replans themselves need (the map versions tried, the replan running, timings)."""

    def __init__(self, nav: Navigator):
        self.nav = nav
        self.link = nav.link
        self.cfg = nav.cfg
        self.tried_version = -2
        self.skipped_version = -2
        self.pending: PendingReplan | None = None
        self.gave_up = False
        self.force = False                   # replan now whatever the map version (a waypoint planned through)
        self.last_off = -1                   # the latest landing off its plan that a replan re-anchored on
        self.done_key: tuple | None = None   # the urgent cause last replanned for (not replanned twice)
        self.dead_ends: dict[int, int] = {}  # rejected step -> the earliest pivot a replan round it found no way from
        self.probe_landed = False            # a replan's stance was refused: replan from the landed feet alone next
        self.stance_refused = False          # the planner refused the feet the robot stands on: the walk ends
        self._end_hold_since: float | None = None  # when the robot began to stand before the queue's last step
        self._reach_checked_version = -2
        self._check_s: list[float] = []      # recent goal-check round trips
        self._overhead_s: list[float] = []   # recent plan round trips less their planning time
        self._planning_s: list[float] = []   # recent planning times

    def new_walk(self) -> None:
        """A new walk starts: what the last one's replans knew is of no use to it."""
        self.gave_up = False
        self.force = False
        self.pending = None
        self.last_off = -1
        self.done_key = None
        self.probe_landed = self.stance_refused = False
        self._end_hold_since = None
        self.dead_ends.clear()

    def _pause(self, rep: NavigationReport, before: int) -> None:
        if self.nav.paused_by_us:
            return
        try:
            self.link.command("pause")
            self.nav.paused_by_us = True
            self.nav.event(rep, f"pausing before step {before}: the replan must come before the queue runs dry")
        except ServiceError as e:
            self.nav.event(rep, f"pause refused: {e.message}")

    def _expected(self, which: list[float], default: float) -> float:
        return max(which[-5:]) if which else default

    def _need(self) -> float:
        """Seconds a replan takes, as the last few did: the goal check, the request's overhead, the planning."""
        return (self._expected(self._check_s, 0.05) + self._expected(self._overhead_s, 0.1)
                + max(self.cfg.min_budget, self._expected(self._planning_s, self.cfg.min_budget)) + self.cfg.margin)

    def _choose_pivot(self, fb: dict[str, Any], now: float, before: int | None = None) -> tuple[int | None, float]:
        """The first unsent step (before step ``before``, if given) whose send time leaves room for a replan, and
        that time."""
        fc = int(fb.get("first_changeable", 0))
        last = max(self.nav.steps) if before is None else min(max(self.nav.steps), before - 1)
        first = fc if before is not None else max(fc, self.nav.wps.min_pivot())
        need = self._need()
        for i in range(first, last + 1):
            if i not in self.nav.steps:
                continue
            t = self.nav.clock.until_sent(i, fb, self.nav.steps, now)
            if t >= need:
                return i, t
        return None, 0.0

    def _budget(self, t_sent: float) -> float:
        if math.isinf(t_sent):
            budget = self.cfg.standing_budget
        else:
            left = t_sent - self.cfg.margin - self._expected(self._overhead_s, 0.1) - self._expected(self._check_s, 0.05)
            budget = min(self.cfg.max_budget, left)
        return max(budget, self.cfg.min_budget)

    def maybe_replan(self, goal: Pose, rep: NavigationReport, now: float) -> None:
        """Start a replan when a step is held, the map rejects a queued step, a landing is off its plan or the map
        grew (or the queue runs low), or look after the one running."""
        fb = self.nav.fb
        if not self.nav.steps or fb.get("state") not in ("ACTIVE", "PAUSED"):
            return
        if self.pending is not None and not self._dropped_for_hold(rep, fb):
            self._tend_pending(rep, now)
            return
        if self.stance_refused:
            return
        done = int(fb.get("last_performed", -1))
        if self.probe_landed and int(fb.get("first_changeable", 0)) - 1 == done and \
                (done in self.nav.steps or done == min(self.nav.steps) - 1):
            # nothing in flight: a replan from the feet as they landed tells whether the robot itself stands on
            # ground the map refuses (a partly planned stance could not)
            self.probe_landed = False
            self.nav.event(rep, f"replanning from step {done} on the actual stance: the last replan's start stance "
                                "was refused")
            self._launch(goal, rep, done, math.inf, self.cfg.hold_budget, done + 1, fixed=True, forced=True)
            return
        urgent = urgent_replan(fb, self.last_off)
        if urgent is not None and urgent.key != self.done_key and self._replan_now(goal, rep, fb, now, urgent):
            return
        self.nav.refresh_route(rep, goal)
        version = self.link.map_version()
        if self.nav.plan_final:
            done = int(fb.get("last_performed", -1))
            if version != self.tried_version and done != self.skipped_version:
                self.skipped_version = done  # one skipped replan per step walked on a grown map
                rep.skipped += 1
            if self.nav.paused_by_us:
                self.nav.resume(rep, now)
            return
        if self.gave_up:
            return
        fc = int(fb.get("first_changeable", 0))
        last = max(self.nav.steps)
        if fc > last:
            self._stop_holding_if_unreachable(rep)
            if self.nav.paused_by_us:  # held with every step sent (a pause that came too late): nothing to wait for
                self.nav.event(rep, "every step is sent: the walk ends at its last step, the next starts from there")
                self.nav.resume(rep, now)
            return  # every step is sent: this walk ends at its last step
        pivot, t_sent = self._choose_pivot(fb, now)
        if version == self.tried_version and not self.force:
            # this map gave no replan: walk on as far as the queue goes, then stand before the last step until
            # the map grows (a replan can still be stitched at it), for max_hold at most
            self._hold_at_end(rep, last, fb, now)
            if self.nav.wps.remaining():  # a waypoint the standing robot sees is beyond reach is missed now
                self._stop_holding_if_unreachable(rep)
            return
        self.tried_version = version
        self.force = False
        if pivot is None:  # no unsent step leaves a replan time enough: the last one, and stand before it if need be
            pivot, t_sent = last, self.nav.clock.until_sent(last, fb, self.nav.steps, now)
        self._launch(goal, rep, pivot, t_sent, self._budget(t_sent), fc)

    def _dropped_for_hold(self, rep: NavigationReport, fb: dict[str, Any]) -> bool:
        """Drop the replan running when step control holds a step it keeps (its pivot is later): the robot stands
        at the held step until a replan replaces it, and the planner runs one plan at a time."""
        pend, hold = self.pending, fb.get("hold")
        if pend is None or not isinstance(hold, dict) or hold.get("kind") not in ("landing", "map"):
            return False
        held = int(hold.get("index", pend.first_new))
        if held >= pend.first_new:
            return False
        self.pending = None
        self.done_key = None
        self.nav.event(rep, f"step {held} is held: the replan from step {pend.pivot}, which keeps it, is dropped")
        try:
            self.link.cancel_plans()
        except ServiceError as e:
            self.nav.event(rep, f"cancelling the dropped replan failed: {e.message}")
        return True

    def _replan_now(self, goal: Pose, rep: NavigationReport, fb: dict[str, Any], now: float, urgent: Urgent) -> bool:
        """Start the replan ``urgent`` calls for (True), or say why there is none to start (False)."""
        fc = int(fb.get("first_changeable", 0))
        if urgent.kind == "landing":
            self.last_off = urgent.key[1]
        if urgent.kind == "hold":
            feet = stance_after_landed(self.nav, urgent.pivot)
            if self.nav.wps.leg_for(urgent.pivot) >= len(self.nav.wps.poses) and \
                    distance(feet.center(), goal) <= self.cfg.goal_tolerance:
                self.done_key = urgent.key
                self.nav.event(rep, f"{urgent.why}; the robot stands at the goal: stopping the walk")
                try:
                    self.link.command("stop")
                except ServiceError as e:
                    self.nav.event(rep, f"stop refused: {e.message}")
                return True
            pivot, t_sent, budget, stand = urgent.pivot, math.inf, self.cfg.hold_budget, False
            self.last_off = max(self.last_off, pivot)  # this replan re-anchors on the landing before the hold
        else:
            before = urgent.before
            if urgent.kind == "map" and before in self.dead_ends:
                before = min(before, self.dead_ends[before])  # no way on from there: replan from an earlier step
            pivot, t_sent = self._choose_pivot(fb, now, before)
            stand = False
            if pivot is None:
                if urgent.kind == "landing":
                    return False  # no time to re-anchor before the next step: walk on, it was checked
                # no step before the rejected one leaves time: replan from the last started one and stand after
                # it, rather than walk on towards what the map rejects
                pivot, t_sent, stand = fc - 1, math.inf, True
            budget = self._budget(t_sent)
        if pivot < fc - 1 or (pivot not in self.nav.steps and pivot != min(self.nav.steps) - 1):
            return False
        self.done_key = urgent.key
        self.nav.event(rep, f"replanning from step {pivot} on the actual stance: {urgent.why}")
        self._launch(goal, rep, pivot, t_sent, budget, fc, fixed=urgent.fixed, forced=True)
        if urgent.kind == "map" and self.pending is not None:
            self.pending.rejected = urgent.before
        if urgent.kind == "map" and stand:
            self._pause(rep, fc)
        return True

    def _launch(self, goal: Pose, rep: NavigationReport, pivot: int, t_sent: float, budget: float, fc: int,
                fixed: bool = False, forced: bool = False) -> None:
        """Run a replan from the stance after step ``pivot`` (as the steps actually landed) on its own thread,
        towards the waypoint a plan from there heads for (``Navigator.leg``), else ``goal``.

        ``fixed``: to the plan's own goal first (a held step: the same goal, from where the robot stands);
        ``forced``: even a goal no nearer than the plan's (the plan must change, not improve)."""
        assert self.nav.start is not None
        pivot_foot = pivot_step(self.nav.steps, pivot, self.nav.start)
        stance = stance_after_landed(self.nav, pivot)
        first_leg = other_leg(pivot_foot.foot.leg)
        leg, target = self.nav.leg(stance, goal, rep, pivot)
        route = self.nav.route_for(stance, goal, leg)
        goal = target
        plan_goal, plan_final = self.nav.plan_goal, self.nav.plan_final
        if plan_goal is not None and self.nav.wps.leg_for(max(self.nav.steps)) != leg:
            plan_goal, plan_final = None, False  # the plan heads for another waypoint: any progress is a gain
        cfg = self.cfg
        refusals: Counter[str] = Counter()

        def work() -> tuple[Pose, bool, PlanOutcome] | None:
            """The farthest accepted stance the planner connects to (a goal it finds cut off by unmapped or
            impassable ground gives way to the next nearer one, while the budget lasts)."""
            t_check = time.monotonic()
            if fixed and plan_goal is not None:
                out = self.link.plan(stance, plan_goal, first_leg, budget, True, cfg.mode)
                if (out.plan is not None and out.plan.steps) or stance_invalid(out) is not None:
                    return plan_goal, plan_final, out  # a refused stance fails every target alike
            gain_from = None if forced else plan_goal
            found = gaining(accepted_targets(self.link, cfg, stance, goal, None, refusals), goal, gain_from,
                            cfg.min_gain)
            self._check_s = (self._check_s + [time.monotonic() - t_check])[-10:]
            out = None
            straight = len(found[:MAX_TARGETS])
            for k, (target, final) in enumerate(tries(self.link, cfg, found, stance, goal, route, gain_from,
                                                      self.nav.route, refusals)):
                if k < straight and out is not None and out.code != ErrorCode.NO_SOLUTION.value:
                    continue  # the straight line's farther stance ran out of time: its nearer ones would too
                spent = time.monotonic() - t_check
                left = budget if math.isinf(t_sent) else budget - spent
                if k > 0 and left < cfg.min_budget:
                    break
                out = self.link.plan(stance, target, first_leg, max(left, cfg.min_budget), True, cfg.mode)
                if out.plan is not None or (out.code != ErrorCode.NO_SOLUTION.value and not route):
                    return target, final, out
            return (target, final, out) if out is not None else None

        landed = pivot <= int(self.nav.fb.get("last_performed", -1))
        self.pending = PendingReplan(pivot, budget, pivot_foot, pivot if pivot >= fc else pivot + 1, leg, landed)
        self.pending.refusals, self.pending.target = refusals, goal
        self.pending.start(work, getattr(self.link, "wake", None))

    def _tend_pending(self, rep: NavigationReport, now: float) -> None:
        """While a replan runs, keep the first step it changes from being sent (pause just before); when it is
        done, stitch it."""
        pend = self.pending
        assert pend is not None
        if not pend.done():
            self._hold_before(rep, pend.first_new, self.nav.fb, now)
            return
        self.pending = None
        if pend.error is not None:
            self._failed(rep, f"replan from step {pend.pivot} failed: {pend.error}")
            self._walk_on(rep, f"no replan from step {pend.pivot}")
            return
        self._note_dead_end(pend)
        if pend.result is None:  # no farther stance accepted yet: nothing asked of the planner
            self.done_key = None
            self._stop_holding_if_unreachable(rep)
            self._end_if_given_up(rep)
            self._walk_on(rep, f"the replan from step {pend.pivot} found no stance farther than the plan's end "
                               f"that the goal check accepts ({refusal_summary(pend.refusals)}; "
                               f"{self.nav.route.describe(pend.target) if pend.target else 'no target'})")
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
            if self._stance_refused(rep, pend, out):
                return
            self._failed(rep, f"replan from step {pivot} failed: {out.code} {out.message}")
            self._stop_holding_if_unreachable(rep)
            self._walk_on(rep, f"no plan from step {pivot}")
            return
        if out.partial:
            rep.partial_plans += 1
        new = self._renumbered(out.plan, pend.pivot_step)
        latest = self.link.feedback(0.0)
        if latest is not None and int(latest.get("walk_id", -1)) == rep.walk_id:
            self.nav.fb = latest
            overlay_landings(self.nav.steps, latest)
        if int(self.nav.fb.get("first_changeable", 0)) > pend.first_new or self.nav.fb.get("state") in ENDED:
            self._failed(rep, f"the replan came late: step {pend.first_new} was sent (budget "
                              f"{1000 * pend.budget:.0f} ms, round trip {1000 * out.round_trip_s:.0f} ms, planning "
                              f"{1000 * planning:.0f} ms)")
            return
        current = dict(self.nav.steps)
        current.setdefault(pivot, pend.pivot_step)
        try:
            reach = self.link.reachability(new)
            merged = stitch_steps(current, new.steps, pivot, reach)
        except (StitchError, ServiceError) as e:
            self._failed(rep, f"the replan does not pass step control's check: {e.message}")
            return
        try:
            reply = self.link.execute(new, "update")
        except ServiceError as e:
            self.done_key = None
            if e.code in RETRYABLE:  # no answer (a restart): not a refusal
                rep.failed += 1
                self.nav.event(rep, f"step control did not take the replan: {e.message} ({e.code.value})")
            else:
                rep.refused += 1
                self.nav.event(rep, f"step control refused the replan: {e.message} ({e.code.value})")
            return
        self.nav.steps = {s.index: s for s in merged.steps}
        moved = float(np.linalg.norm(merged.transform.position[:2])) > 1e-3 or abs(merged.transform.yaw) > 1e-3
        rep.stitched += 1
        self._end_hold_since = None
        self.nav.event(rep, f"stitched a new plan at step {reply.get('pivot', pivot)} ({len(out.plan.steps)} steps, "
                             f"{1000 * out.round_trip_s:.0f} ms{', partial' if out.partial else ''}) towards "
                             f"({target.x:.2f}, {target.y:.2f})" + (" (the goal)" if final and not out.partial else ""))
        self.nav.planned(rep, pend.leg, target if not out.partial else end_pose(new),
                         final and not out.partial and not moved, max(self.nav.steps))
        if self.nav.paused_by_us:
            self.nav.resume(rep, time.monotonic())

    def _renumbered(self, plan: StepPlan, pivot_step: Step) -> StepPlan:
        """The replan as an update: the pivot step as the replan started from it, then the new steps after it."""
        out = StepPlan.from_dict(plan.to_dict())
        steps = [pivot_step.copy()]
        for i, s in enumerate(plan.steps):
            s = s.copy()
            s.index = pivot_step.index + 1 + i
            steps.append(s)
        out.steps = steps
        out.start = self.nav.start.copy() if self.nav.start is not None else None
        return out


def stance_after_landed(nav: Navigator, pivot: int) -> Feet:
    """Both feet once step ``pivot`` is done, each as it actually landed when it did (the walk's steps carry the
    feedback's landings), the pivot itself planned while it is in flight."""
    assert nav.start is not None
    steps = dict(nav.steps)
    steps.setdefault(pivot, pivot_step(nav.steps, pivot, nav.start))
    return stance_after(steps, pivot, nav.start)
