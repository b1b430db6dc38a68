"""Re-anchoring through the navigation loop (real planner, real executor, in one process): a slip that makes the
next step unreachable holds the queue, a replan from where the feet actually landed replaces the held step, and
the walk ends in one walk with the actual feet at the goal; the pieces of the re-anchoring on their own."""
from __future__ import annotations

import pytest

from common.model.messages import Feet, Pose
from common.pluginlib.config import parameter_sets
from common.walking.navigation_link import NavigationSettings
from common.walking.reachability import ReachabilityModel
from common.walking.reanchoring import overlay_landings, pivot_step, urgent_replan
from common.walking.walk_driver import Navigator
from tests.step_control.sc_helpers import straight_plan
from tests.step_control.test_holds import ScriptedLandings


def test_a_slip_that_makes_the_next_step_unreachable_is_replanned_from_the_actual_stance(link_factory):
    ctrl = ScriptedLandings({2: 0.07, 3: 0.07}, speed=0.3)  # two feet slip 7 cm toward the other one
    link = link_factory(speed=0.3, controller=ctrl)
    lines: list[str] = []
    rep = Navigator(link, NavigationSettings(timeout=60), say=lines.append).walk_to(Pose.from_xyz_rpy(2.5, 0, 0))
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    assert rep.walks == 1 and rep.refused == 0, text
    fb = link.ex.feedback()
    assert fb.holds["count"] >= 1 and fb.holds["max_s"] <= 1.0, (fb.holds, text)
    assert "is held" in text and "replanning from step" in text, text
    # the held step was replaced: every step swung is reachable from where the one before it actually landed
    reach = ReachabilityModel.from_params(parameter_sets()["default"])
    assert [s.index for s in ctrl.swung] == list(range(len(ctrl.swung)))
    for before, step in zip(ctrl.landed, ctrl.swung[1:]):
        assert reach.why_not(before, step) is None, (step.index, reach.why_not(before, step))
    feet = link.ex.feet()
    assert abs(feet.center().x - 2.5) <= 0.05 and abs(feet.center().y) <= 0.05


def test_the_landings_are_laid_over_the_planned_steps():
    steps = {s.index: s for s in straight_plan(4).steps}
    fb = {"landings": [{"index": 1, "leg": "right", "actual": {"position": [0.5, -0.08, 0.0],
                                                                 "orientation": [0, 0, 0, 1]}},
                       {"index": 9, "leg": "left", "actual": {"position": [9, 9, 9], "orientation": [0, 0, 0, 1]}},
                       {"index": 2, "leg": "right", "actual": {"position": [0.75, 0.11, 0.0],
                                                                 "orientation": [0, 0, 0, 1]}}]}
    assert overlay_landings(steps, fb) == 1  # step 9 is not the walk's, step 2 moves the other leg
    assert steps[1].foot.pose.y == pytest.approx(-0.08) and steps[2].foot.pose.y == pytest.approx(0.11)
    start = Feet.from_pose(Pose(), 0.22)
    before_first = pivot_step(steps, -1, start)
    assert before_first.index == -1 and before_first.foot.leg == "right"  # step 0 moves the left foot


def test_what_calls_for_a_replan_now():
    hold = {"index": 5, "kind": "landing", "reason": "not reachable", "since": 1.0}
    u = urgent_replan({"hold": hold, "first_changeable": 5}, -1)
    assert u.kind == "hold" and u.pivot == 4
    assert urgent_replan({"hold": dict(hold, kind="map_check")}, -1) is None  # a check in flight: wait for it
    u = urgent_replan({"first_changeable": 3, "invalid_steps": [{"index": 2, "reason": "old", "version": 4},
                                                                {"index": 7, "reason": "box", "version": 5}]}, -1)
    assert u.kind == "map" and u.before == 7 and u.pivot is None
    landings = [{"index": 3, "off": True}, {"index": 4, "off": False}]
    assert urgent_replan({"first_changeable": 6, "landings": landings}, -1).key == ("landing", 3)
    assert urgent_replan({"first_changeable": 6, "landings": landings}, 3) is None
    assert urgent_replan({"first_changeable": 6, "landings": [dict(r, off=False) for r in landings]}, -1) is None


class DeadEndLink:
    """A navigation link whose planner finds no first step from any stance: it records where each replan
    started (the x of the stance centre); every goal is accepted, and the walk stays paused."""

    def __init__(self):
        self.starts: list[float] = []
        self.commands: list[str] = []

    def map_version(self) -> int:
        return 7

    def check_goals(self, start, goals, mode, diagnose=False):
        return [(True, "", "", True)] * len(goals)

    def plan(self, start, goal, first_leg, budget, first_solution_only, mode):
        from common.walking.navigation_link import PlanOutcome
        self.starts.append(round(start.center().x, 3))
        return PlanOutcome(None, "NO_SOLUTION", "none of the 180 first steps from the start is valid")

    def command(self, command):
        self.commands.append(command)
        return {}


def test_a_replan_round_a_rejected_step_that_finds_no_first_step_starts_earlier_next_time():
    """flat_late_box seed 3: the map rejected step 16, the replan from step 15 (the first unsent one) found no
    first step from beside the box, and every later one tried step 15 again for 30 s. After a dead end the next
    replan round the same step starts at the last step sent, replacing the step that led into the corner."""
    import time

    from common.walking.walk_report import NavigationReport
    link = DeadEndLink()
    nav = Navigator(link, NavigationSettings(timeout=60, body_path_distance=float("inf")))  # no body path here
    plan = straight_plan(18)
    nav.start, nav.steps = plan.start, {s.index: s for s in plan.steps}
    rep = NavigationReport(goal=(5.0, 0.0, 0.0))
    rp = nav.replanner
    for version in (35, 36):
        nav.fb = {"state": "PAUSED", "walk_id": 1, "last_performed": 13, "first_changeable": 15,
                  "invalid_steps": [{"index": 16, "reason": "collides", "version": version}]}
        rp.maybe_replan(Pose.from_xyz_rpy(5.0, 0, 0), rep, time.monotonic())
        assert rp.pending is not None
        deadline = time.monotonic() + 5
        while not rp.pending.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        rp.maybe_replan(Pose.from_xyz_rpy(5.0, 0, 0), rep, time.monotonic())  # tends the finished replan
        assert rp.pending is None
    starts = [e for e in rep.events if e.startswith("replanning from step")]
    assert starts[0].startswith("replanning from step 15") and starts[1].startswith("replanning from step 14"), starts
    assert link.starts[0] > link.starts[-1]
