"""What a walk does while a replan cannot help yet: hold before a step, end a stand that lasts too long, walk on
after a replan that brought nothing, and give a goal up when a refused stance or a walled-off goal says so.

A mixin of ``replanning.Replanner``: the methods read the replanner's navigator, settings and link."""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Pose
from common.walking.goal_choice import (
    distance,
    goal_status,
    stance_after,
    stance_invalid,
)
from common.walking.navigation_link import PlanOutcome
from common.walking.walk_report import NavigationReport

if TYPE_CHECKING:
    from common.walking.replanning import PendingReplan


class ReplanHolds:
    """The replanner's holds, stands and give-ups (mixed into ``Replanner``)."""

    def _hold_before(self, rep: NavigationReport, index: int, fb: dict[str, Any], now: float) -> None:
        """Pause the walk before step ``index`` is sent, when it would be sent within the margin (step control
        holding at it, or before it, already keeps it from being sent)."""
        if self.nav.paused_by_us or fb.get("state") == "PAUSED":
            return
        hold = fb.get("hold")
        if isinstance(hold, dict) and int(hold.get("index", index + 1)) <= index:
            return
        if 0 <= self.nav.clock.until_sent(index, fb, self.nav.steps, now) <= self.cfg.margin:
            self._pause(rep, index)

    def _hold_at_end(self, rep: NavigationReport, last: int, fb: dict[str, Any], now: float) -> None:
        """Stand before the queue's last step while the map may still grow a farther stance, for ``max_hold`` at
        most; then say so and let the walk end at its last step."""
        if not self.nav.paused_by_us:
            self._hold_before(rep, last, fb, now)
            return
        if self._end_hold_since is None:
            self._end_hold_since = self.nav.standing_since() or now
        elif now - self._end_hold_since > self.cfg.max_hold:
            self.gave_up = True
            assert self.nav.start is not None
            short = distance(stance_after(self.nav.steps, last, self.nav.start).center(),
                             Pose.from_xyz_rpy(rep.goal[0], rep.goal[1], 0.0))
            self.nav.event(rep, f"no replan brought a stance farther than the plan's end within "
                                f"{self.cfg.max_hold:g} s: the walk ends at its last step, {short:.2f} m short of "
                                "the goal")
            self.nav.resume(rep, now)

    def _walk_on(self, rep: NavigationReport, why: str) -> None:
        """A replan that brought no plan while the robot stands paused for it: walk on with the queued steps (step
        control still checks each before it is sent), saying why; a stand before the queue's last step is
        ``_hold_at_end``'s to end."""
        fc = int(self.nav.fb.get("first_changeable", 0))
        if not self.nav.paused_by_us or self.gave_up or not self.nav.steps or fc >= max(self.nav.steps):
            return
        self.nav.event(rep, f"{why}: walking on with the queued steps")
        self.nav.resume(rep, time.monotonic())

    def _failed(self, rep: NavigationReport, text: str) -> None:
        rep.failed += 1
        self.done_key = None  # the cause of an urgent replan is still there: try again
        self.nav.event(rep, text)
        self._end_if_given_up(rep)

    def _end_if_given_up(self, rep: NavigationReport) -> None:
        """The goal was given up (walled off) and no replan gets nearer the stance the walk stops at: the walk ends
        at its last step rather than standing for the map."""
        if rep.unreachable and not self.gave_up:
            self.gave_up = True
            self.nav.event(rep, "no plan gets nearer the reachable stance: the walk ends at its last step")
            self.nav.resume(rep, time.monotonic())


    def _stance_refused(self, rep: NavigationReport, pend: PendingReplan, out: PlanOutcome) -> bool:
        """A replan the planner refused for its start stance: from feet that all landed, the walk ends here saying
        why (True); from a stance with a planned foot, the next replan starts from the landed feet alone."""
        why = stance_invalid(out)
        if why is None:
            return False
        if not pend.landed:
            self.probe_landed = True
            return False
        self.gave_up = self.stance_refused = True
        rep.failed += 1
        rep.unreachable = why.reason_code
        self.nav.event(rep, f"the goal cannot be reached ({why.reason_code}): {why.reason} (after step "
                            f"{pend.pivot}); stopping the walk")
        try:
            self.link.command("stop")
        except ServiceError as e:
            self.nav.event(rep, f"stop refused: {e.message}")
        return True

    def _note_dead_end(self, pend: PendingReplan) -> None:
        """A replan round a rejected step that found no first step at all from its pivot's stance: the next one
        round that step starts earlier (the queued steps up to the pivot lead into a corner)."""
        if pend.rejected is None or pend.result is None:
            return
        out = pend.result[2]
        if out.plan is None and out.code == ErrorCode.NO_SOLUTION.value:
            self.dead_ends[pend.rejected] = min(self.dead_ends.get(pend.rejected, pend.pivot), pend.pivot)

    def _stop_holding_if_unreachable(self, rep: NavigationReport) -> None:
        """While the robot stands held for a replan that brings nothing, ask whether the goal is beyond reach for
        good from where the queue ends (``goal_choice.goal_status``, once per map version); if so, stop replanning
        and let the walk end at its last step, the nearest stance it can reach."""
        version = self.link.map_version()
        if not self.nav.paused_by_us or not self.nav.steps or self.nav.start is None or \
                version == self._reach_checked_version:
            return
        self._reach_checked_version = version
        wps = self.nav.wps
        leg = wps.leg_for(max(self.nav.steps))
        goal = wps.target(Pose.from_xyz_rpy(rep.goal[0], rep.goal[1], 0.0, yaw=rep.goal[2]), leg)
        status = goal_status(self.link, stance_after(self.nav.steps, max(self.nav.steps), self.nav.start), goal,
                             self.cfg.mode)
        if status.ok or not status.final or self.nav.body_path_leads_there(status, goal):
            return
        if leg < len(wps.poses):  # this waypoint, not the walk, is given up: plan on past it
            if leg == wps.next:
                self.nav.miss_waypoint(rep, status.reason_code, status.reason)
                self.force = True
            else:  # the robot has the waypoint before it still to pass: walk there, the next walk goes on
                self.gave_up = True
                self.nav.resume(rep, time.monotonic())
            return
        self.gave_up = True
        rep.unreachable = status.reason_code
        self.nav.event(rep, f"the goal cannot be reached ({status.reason_code}): {status.reason}; the walk ends "
                            "at its last step, the nearest stance reached")
        self.nav.resume(rep, time.monotonic())
