"""The walk driver: ``Navigator.walk_to`` plans from the standing robot to the farthest stance on the line to the
goal that the planner's goal check accepts, starts the walk, follows its feedback (the replans are the
``Replanner``'s) and starts a new walk when one ends short, until the goal is reached or it cannot be.
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, Step
from common.walking.body_route import BodyRoute
from common.walking.goal_choice import (
    accepted_targets,
    distance,
    end_pose,
    goal_status,
    refusal_summary,
    stance_after,
    stance_invalid,
    tries,
    unreachable,
)
from common.walking.navigation_link import ENDED, RETRYABLE, NavigationLink, NavigationSettings
from common.walking.reanchoring import overlay_landings
from common.walking.replanning import Replanner
from common.walking.walk_clock import WalkClock
from common.walking.walk_report import NavigationReport
from common.walking.walk_targets import WalkTargets
from common.walking.waypoints import Waypoints


class Navigator(WalkTargets):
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
        self.paused_by_us = False
        self._wait_started: float | None = None
        self.wps = Waypoints([])
        self.route = BodyRoute(link, self.cfg)
        self._leg_checked: dict[int, int] = {}  # waypoint -> the map version the goal check last judged it on
        self._observed = -2
        self._asked = -2
        self._forced_in_wait = False
        self.stuck = False  # the footstep plans get no nearer: a body path's NO_PATH now gives the target up
        self.replanner = Replanner(self)

    # ------------------------------------------------------------------ helpers

    def event(self, rep: NavigationReport, text: str) -> None:
        """Record ``text`` as the navigation's latest message, tell the user and publish the progress."""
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

    def _feet(self, fallback: Feet | None) -> Feet:
        """The robot's feet, waiting out a step_control restart (the fallback, if any, after that)."""
        for _ in range(6):
            try:
                return self.link.feet()
            except ServiceError:
                if fallback is not None:
                    return fallback
        return self.link.feet()

    def _feet_after_walk(self) -> Feet:
        """The feet once ``robot/feet`` shows where the ended walk's last step landed (the walk's FINISHED feedback
        can overtake it, and a walk planned from the feet before would start two steps back): 1 s at most."""
        feet = self._feet(None)
        done = int(self.fb.get("last_performed", -1))
        if done not in self.steps or self.start is None:
            return feet
        landed = stance_after(self.steps, done, self.start)
        until = time.monotonic() + 1.0
        while distance(feet.center(), landed.center()) > 0.02 and time.monotonic() < until:
            time.sleep(0.02)
            feet = self._feet(None)
        return feet

    # ------------------------------------------------------------------ the loop

    def walk_to(self, goal: Pose, stop: threading.Event | None = None,
                waypoints: Sequence[Pose] = ()) -> NavigationReport:
        """Walk through ``waypoints`` in order (each passed within ``waypoint_tolerance``, or missed with its reason)
        until the feet centre is within ``goal_tolerance`` of ``goal`` (or it cannot, or ``stop`` is set)."""
        stop = stop or threading.Event()
        self.wps = Waypoints(list(waypoints), self.cfg.waypoint_tolerance)
        self.route = BodyRoute(self.link, self.cfg)
        self.stuck = False
        self._leg_checked = {}
        rep = NavigationReport(goal=[goal.x, goal.y, goal.yaw], waypoints=self.wps.report() if waypoints else None)
        t0 = time.monotonic()
        deadline = t0 + self.cfg.timeout
        try:
            while not stop.is_set() and time.monotonic() < deadline:
                feet = self._feet_after_walk() if rep.walks else self._feet(None)
                self.observe(rep, feet)
                rep.distance_to_go_m = distance(feet.center(), goal)
                if self.wps.resolved() and rep.distance_to_go_m <= self.cfg.goal_tolerance:
                    break
                if rep.walks >= self.cfg.max_walks + len(self.wps.poses):
                    self.event(rep, f"gave up after {rep.walks} walks")
                    break
                if not self._start_walk(feet, goal, rep, stop, deadline):
                    break
                self._follow(goal, rep, stop, deadline)
                if self.fb.get("state") == "FAILED" or self.fb.get("stopped") or rep.unreachable:
                    break
        finally:
            try:
                feet = self._feet_after_walk() if rep.walks else self.link.feet()
            except ServiceError:
                feet = None
            rep.goal_error_m = distance(feet.center(), goal) if feet is not None else None
            rep.distance_to_go_m = rep.goal_error_m
            rep.reached = rep.goal_error_m is not None and rep.goal_error_m <= self.cfg.goal_tolerance \
                and self.wps.resolved()
            rep.duration_s = time.monotonic() - t0
            rep.body_path_ms = list(self.route.round_trips_ms)
            if stop.is_set():
                rep.state = "STOPPED"
            elif rep.reached:
                rep.state = "REACHED"
            else:
                rep.state = "FAILED"
            err = f"{rep.goal_error_m:.3f} m" if rep.goal_error_m is not None else "unknown distance"
            self.event(rep, f"navigation {rep.state.lower()}: {err} from the goal after "
                            f"{rep.walks} walk(s), {rep.stitched} replan(s) stitched" + self._waypoint_summary())
        return rep

    def _start_walk(self, feet: Feet, goal: Pose, rep: NavigationReport, stop: threading.Event,
                    deadline: float) -> bool:
        """Plan from the standing robot to the farthest accepted stance and start the walk; False if it cannot."""
        rep.state = "PLANNING"
        standing_since = time.monotonic()
        wait_until = standing_since + self.cfg.max_wait
        last_failure = ""
        self.wps.new_walk()
        leg, target = self.leg(feet, goal, rep)
        if self.route.wanted(feet, target):
            self._ask_route(feet, goal, leg)
        beyond = self._beyond_reach(feet, target) if rep.walks and not rep.unreachable else False
        restarts = 0
        while not stop.is_set() and time.monotonic() < min(deadline, wait_until):
            if self._dead_end(rep, feet, goal, leg, target):
                self.event(rep, f"the robot stands at the nearest reachable stance, {distance(feet.center(), goal):.2f}"
                                " m from the goal: no walk gets nearer")
                return False
            chosen = None
            refusals: Counter[str] = Counter()
            found = accepted_targets(self.link, self.cfg, feet, target, None, refusals)
            for cand in tries(self.link, self.cfg, found, feet, target, self.route_for(feet, goal, leg), None,
                              self.route, refusals):
                if beyond and cand[1]:
                    continue  # the goal itself, which the goal check says no plan reaches: only nearer stances
                out = self.link.plan(feet, cand[0], "auto", self.cfg.first_budget, False, self.cfg.mode)
                if out.plan is not None and out.plan.steps:
                    chosen = cand, out.plan
                    break
                why = stance_invalid(out)  # planned from the robot's own feet: the stance it really stands on
                if why is not None:
                    rep.unreachable = why.reason_code
                    self.event(rep, f"the goal cannot be reached ({why.reason_code}): {why.reason}")
                    return False
                failure = f"planning to ({cand[0].x:.2f}, {cand[0].y:.2f}) failed: {out.code} {out.message}"
                if failure != last_failure:  # a retry that fails the same way is not news
                    self.event(rep, failure)
                last_failure = failure
            if chosen is None:
                self.stuck = True
                if self._ask_route(feet, goal, leg) and not rep.unreachable:  # walled off: head for the path's end
                    leg, target = self.leg(feet, goal, rep)
                    beyond = False
                    continue
                if leg >= len(self.wps.poses) and rep.unreachable:
                    self.event(rep, "no plan gets nearer the walled-off goal than here")
                    return False
                if leg < len(self.wps.poses):
                    why = unreachable(self.link, self.cfg, feet, target, time.monotonic() - standing_since,
                                      last_failure)
                    if why is not None:  # this waypoint, not the walk, is given up
                        self.miss_waypoint(rep, why.reason_code, why.reason)
                        leg, target = self.leg(feet, goal, rep)
                        standing_since, wait_until, last_failure = time.monotonic(), time.monotonic() + \
                            self.cfg.max_wait, ""
                        beyond = False
                        continue
                elif self._gave_up_unreachable(rep, feet, goal, time.monotonic() - standing_since, last_failure):
                    return False
                self._publish(rep)
                stop.wait(0.5)
                continue
            (end, final), plan = chosen
            partial = bool(plan.data.get("partial"))
            if partial:  # the planner's best so far when its time ran out: walk it, replan from it
                end, final = end_pose(plan), False
            try:
                reply = self.link.execute(plan, "new")
            except ServiceError as e:
                self.event(rep, f"step control refused the plan: {e.message} ({e.code.value})")
                moved = e.code == ErrorCode.INVALID_START and restarts < 2  # planned from feet read before a landing
                if e.code in RETRYABLE or moved:
                    restarts += moved
                    stop.wait(0.5)
                    feet = self._feet(feet)
                    continue
                return False
            self.steps = {s.index: s.copy() for s in plan.steps}
            self.start = plan.start.copy() if plan.start is not None else feet.copy()
            self.replanner.new_walk()  # a replan of the last walk still running is of no use to this one
            self._observed = -2
            self.planned(rep, leg, end, final, plan.steps[-1].index)
            self.paused_by_us = False
            self.clock = WalkClock(self.clock.ratio)
            self.fb = dict(reply.get("feedback") or {})
            rep.walk_id = int(reply.get("walk_id", -1))
            rep.walks += 1
            rep.state = "WALKING"
            what = "the goal" if leg >= len(self.wps.poses) else f"waypoint {leg}"
            self.event(rep, f"walking: walk {rep.walk_id}, {len(plan.steps)} steps to ({end.x:.2f}, "
                            f"{end.y:.2f})" + (" (a partial plan)" if partial else "")
                            + (f" ({what})" if final else f", {distance(end, target):.2f} m short of {what}"))
            return True
        if last_failure:
            self.event(rep, f"no plan from here to a stance ahead within {self.cfg.max_wait:g} s (last: "
                            f"{last_failure})")
        else:
            self.event(rep, f"no stance ahead on mapped ground that the planner accepts as a goal "
                            f"({refusal_summary(refusals)}; "
                            + (self.route.describe(target) if self.route.wanted(feet, target) else "straight line")
                            + ")")
        return False

    def _beyond_reach(self, feet: Feet, goal: Pose) -> bool:
        """Whether the goal check says, for good, that no plan from ``feet`` reaches the goal (after a walk that
        ended short: the next one then heads only for nearer stances, never into the goal's partial plans)."""
        status = goal_status(self.link, feet, goal, self.cfg.mode)
        return not status.ok and status.final and not self.body_path_leads_there(status, goal)

    def _gave_up_unreachable(self, rep: NavigationReport, feet: Feet, goal: Pose, standing_s: float,
                             last_failure: str) -> bool:
        """Give the goal up, saying why, when the robot standing on ``feet`` can get no nearer and the goal check
        says it is beyond reach (``goal_choice.unreachable``); True if it did."""
        why = unreachable(self.link, self.cfg, feet, goal, standing_s, last_failure)
        if why is None or self.body_path_leads_there(why, goal):
            return False
        rep.unreachable = why.reason_code or "NO_PATH"
        self.event(rep, f"the goal cannot be reached ({rep.unreachable}): {why.reason}; stopping at the nearest "
                        f"stance reached, {distance(feet.center(), goal):.2f} m from the goal")
        return True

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
                overlay_landings(self.steps, fb)
                self.clock.observe(fb, self.steps, now)
                done = int(fb.get("last_performed", -1))
                if done != self._observed and done in self.steps and self.start is not None:
                    self._observed = done
                    self.observe(rep, stance_after(self.steps, done, self.start), done)
            fb = self.fb
            if fb.get("state") in ENDED:
                self._end_wait(rep, now)
                self.event(rep, f"walk {rep.walk_id} {fb.get('state')} after step {fb.get('last_performed')}: "
                                f"{fb.get('message', '')}")
                return
            if fb.get("state") == "PAUSED" and fb.get("recovered"):
                self.event(rep, "step control came back from its journal paused mid-walk: resuming")
                self.paused_by_us = True
                self.resume(rep, now)
                self.fb = dict(fb, recovered=False)
                continue
            if fb.get("state") == "PAUSED" and self.paused_by_us and self._wait_started is None:
                self._wait_started = now
                rep.waits += 1
                rep.state = "WAITING"
                self.event(rep, f"waiting standing after step {fb.get('last_performed')} for a replan")
            if self._wait_started is not None and now - self._wait_started > self.cfg.max_wait:
                self.event(rep, f"no replan for {self.cfg.max_wait:g} s: the walk ends at its last step")
                self.replanner.gave_up = True
                self.resume(rep, now)
            else:
                self.replanner.maybe_replan(goal, rep, now)
            if now - last_pub > 0.5:
                done = int(fb.get("last_performed", -1))
                if done in self.steps and self.start is not None:
                    rep.distance_to_go_m = distance(stance_after(self.steps, done, self.start).center(), goal)
                self._publish(rep)
                last_pub = now

    def standing_since(self) -> float | None:
        """When the robot began to stand paused for a replan (monotonic), or None while it walks."""
        return self._wait_started

    def _end_wait(self, rep: NavigationReport, now: float) -> None:
        self._forced_in_wait = False
        if self._wait_started is not None:
            w = now - self._wait_started
            rep.wait_s += w
            rep.max_wait_s = max(rep.max_wait_s, w)
            self._wait_started = None

    def resume(self, rep: NavigationReport, now: float) -> None:
        """Resume a walk this navigator paused, ending the wait it counts."""
        if not self.paused_by_us:
            return
        self.paused_by_us = False
        try:
            self.link.command("resume")
        except ServiceError as e:
            self.event(rep, f"resume refused: {e.message}")
        self._end_wait(rep, now)
        self.clock.restart()
        rep.state = "WALKING"
