"""Where a walk heads, for the walk driver (``Navigator`` mixes it in): the waypoint or goal a plan goes for (its
leg), the waypoints passed and missed, and the body path that far legs may follow and that says when a target
is walled off.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

from common.model.messages import Feet, Pose, Step
from common.walking.body_route import BodyRoute
from common.walking.goal_choice import GoalStatus, distance, goal_status, stance_after
from common.walking.navigation_link import BodyPathAnswer, NavigationLink, NavigationSettings
from common.walking.walk_report import NavigationReport
from common.walking.waypoints import Waypoints

if TYPE_CHECKING:
    from common.walking.replanning import Replanner


class WalkTargets:
    """The leg choice of a ``Navigator``: its waypoints (``wps``) and its body path (``route``); it uses the
    navigator's ``event``, ``resume`` and ``_feet`` and the walk state declared here."""

    link: NavigationLink
    cfg: NavigationSettings
    wps: Waypoints
    route: BodyRoute
    stuck: bool
    plan_goal: Pose | None
    plan_final: bool
    steps: dict[int, Step]
    start: Feet | None
    paused_by_us: bool
    replanner: Replanner
    _wait_started: float | None
    _leg_checked: dict[int, int]
    _asked: int
    _forced_in_wait: bool

    # ------------------------------------------------------------------ waypoints

    def _waypoint_summary(self) -> str:
        if not self.wps.poses:
            return ""
        w = self.wps
        return f"; waypoints: {len(w.done)} passed, {len(w.missed)} missed, {len(w.remaining())} left"

    def observe(self, rep: NavigationReport, stance: Feet, performed: int | None = None) -> None:
        """Mark the waypoints the robot's stance (as the feet landed) passed, or passed by too far."""
        if self.wps.resolved():
            return
        missed = len(self.wps.missed)
        for i in self.wps.observe(stance, performed):
            self.event(rep, f"waypoint {i} ({self.wps.poses[i].x:.2f}, {self.wps.poses[i].y:.2f}) passed")
        for m in self.wps.missed[missed:]:
            self.event(rep, f"waypoint {m.index} missed ({m.reason_code}): {m.reason}")
        rep.waypoints = self.wps.report()

    def miss_waypoint(self, rep: NavigationReport, reason_code: str, reason: str) -> None:
        """Give the next waypoint up with the reason; the walk goes on to the one after it (or the goal)."""
        i = self.wps.miss(reason_code, reason)
        rep.waypoints = self.wps.report()
        self.event(rep, f"waypoint {i} missed ({self.wps.missed[-1].reason_code}): {reason}; going on")

    def leg(self, stance: Feet, goal: Pose, rep: NavigationReport, pivot: int | None = None) -> tuple[int, Pose]:
        """The waypoint (or, as ``len(waypoints)``, the goal) a plan from ``stance`` after step ``pivot`` heads for,
        and its pose; a next waypoint the goal check says is beyond reach for good is missed at once (asked once
        per map version)."""
        while True:
            leg = self.wps.leg_for(pivot)
            walled = self.route.no_path(self.wps.target(goal, leg)) if self.stuck else None
            if leg >= len(self.wps.poses):
                if walled is None:
                    return leg, goal
                self._give_up_goal(rep, walled, goal)
                return leg, walled.path[-1].copy()
            if walled is not None and leg == self.wps.next:
                self.miss_waypoint(rep, walled.reason_code, walled.reason)
                continue
            version = self.link.map_version()
            if leg == self.wps.next and self._leg_checked.get(leg) != version:
                self._leg_checked[leg] = version
                status = goal_status(self.link, stance, self.wps.poses[leg], self.cfg.mode)
                if not status.ok and status.final and not self.body_path_leads_there(status, self.wps.poses[leg]):
                    self.miss_waypoint(rep, status.reason_code, status.reason)
                    continue
            return leg, self.wps.poses[leg]

    # ------------------------------------------------------------------ the body path

    def route_for(self, stance: Feet, goal: Pose, leg: int) -> list[Pose] | None:
        """The body path a plan to ``leg`` may follow when the straight line gives none: the latest one found for
        it, when it is a far target; None: the straight line only."""
        target = self.wps.target(goal, leg)
        return self.route.path_for(target) if self.route.wanted(stance, target) else None

    def refresh_route(self, rep: NavigationReport, goal: Pose) -> None:
        """While walking: re-ask the body path as the map grows, once the walk has used one or while the robot
        stands held; an answer that says NO_PATH, or comes while the robot stands held, makes the walk replan now."""
        if self.plan_final or self.start is None or not self.steps:
            return
        target = self.wps.target(goal, self.wps.leg_for(max(self.steps)))
        feet = stance_after(self.steps, max(self.steps), self.start)
        held = self.paused_by_us and self._wait_started is not None and \
            time.monotonic() - self._wait_started >= self.cfg.body_path_interval
        if held or (self.route.engaged and self.route.wanted(feet, target)):
            self.route.refresh(self._feet(feet), target, self.link.map_version(), commit=held or self.stuck)
        if held and not self._forced_in_wait and self.route.path_for(target) and self.route.wanted(feet, target):
            self._forced_in_wait = True  # one more replan standing, on the same map: the body path's way may do
            self.replanner.force = True
        if self.route.news:  # walled off, or a way round, for the robot standing held: replan now
            self.route.news = False
            if held:
                self.stuck = True
                walled = self.route.no_path(target)
                if walled is not None and target is goal and walled.path and \
                        distance(feet.center(), walled.path[-1]) <= 2 * self.cfg.min_advance:
                    self._give_up_goal(rep, walled, goal)  # it stands about as near as it gets: end the walk here
                    self.replanner.gave_up = True
                    self.resume(rep, time.monotonic())
                else:
                    self.replanner.force = True

    def _give_up_goal(self, rep: NavigationReport, walled: BodyPathAnswer, goal: Pose) -> None:
        """Say, once, that the body path finds the goal walled off and where the walk stops instead."""
        if rep.unreachable:
            return
        rep.unreachable = walled.reason_code
        end = walled.path[-1] if walled.path else None
        where = f"({end.x:.2f}, {end.y:.2f}), {distance(end, goal):.2f} m from the goal" if end else "here"
        self.event(rep, f"the goal cannot be reached ({walled.reason_code}): {walled.reason} (body path, answered "
                        f"in {1000 * walled.round_trip_s:.0f} ms); stopping at the nearest reachable stance, {where}")

    def _dead_end(self, rep: NavigationReport, feet: Feet, goal: Pose, leg: int, target: Pose) -> bool:
        """Whether the robot already stands at the end of a walled-off goal's body path (no walk gets nearer)."""
        if leg < len(self.wps.poses) or not self.stuck or self.route.no_path(goal) is None:
            return False
        return distance(feet.center(), target) <= self.cfg.min_advance

    def _ask_route(self, feet: Feet, goal: Pose, leg: int) -> bool:
        """Ask the body path now (the robot stands) once per map version; True when it says the target is walled
        off."""
        target = self.wps.target(goal, leg)
        if self._asked != self.link.map_version():
            self._asked = self.link.map_version()
            self.route.ask(feet, target, commit=self.stuck)
        return self.route.no_path(target) is not None

    def planned(self, rep: NavigationReport, leg: int, target: Pose, reached: bool, last_index: int) -> None:
        """The walk's plan now heads for ``leg`` and ends at ``target`` (step ``last_index``; ``reached``: the plan
        ends at the leg's pose). A plan through a waypoint goes on at once towards the next one."""
        self.wps.planned(leg, reached, last_index)
        self.plan_goal = target
        self.plan_final = reached and leg >= len(self.wps.poses)
        if reached and not self.plan_final:
            self.replanner.force = True
            self.event(rep, f"the plan reaches waypoint {leg} at step {last_index}: planning on from there")

    def body_path_leads_there(self, status: GoalStatus, goal: Pose) -> bool:
        """Whether the goal check's final verdict is only that the goal lies off the map, or cut off within the
        footstep search's region round stance and goal (NO_PATH), while a body path, which searches the whole map
        and past a rolling window's edges, leads there: walking along it brings the goal onto the map, or round
        the wall between (a dead end seen late: its way out runs back, outside that region)."""
        return status.reason_code in ("OFF_MAP", "NO_PATH") and self.route.path_for(goal) is not None \
            and self.route.no_path(goal) is None
