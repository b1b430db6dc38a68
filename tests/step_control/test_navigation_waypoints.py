"""Walks through waypoints over the real planner and step executor, in one process: the robot passes each in
order in one walk, without stopping, and a waypoint it cannot reach is missed with the goal check's reason while
the walk goes on to the goal."""
from __future__ import annotations

import math

import pytest

from common.model.messages import Pose
from common.walking.navigation_link import NavigationSettings
from common.walking.walk_driver import Navigator
from common.walking.walk_report import NavigationReport
from common.walking.waypoints import Waypoints, waypoint_poses
from tests.e2e.test_perturbed_unreachable import DiagnosingLink
from tests.step_control import test_navigation_loop
from tests.step_control.test_navigation_loop import InProcessLink


def test_a_yaw_not_given_faces_the_next_waypoint_then_the_goal():
    goal = Pose.from_xyz_rpy(2.0, 2.0, 0.0, yaw=0.5)
    wps = waypoint_poses([(1.0, 0.0, None), (1.0, 1.0), (0.0, 0.0, 0.25)], goal)
    assert wps[0].yaw == pytest.approx(math.pi / 2) and wps[1].yaw == pytest.approx(-3 * math.pi / 4)
    assert wps[2].yaw == pytest.approx(0.25)


def test_an_anchored_waypoint_sends_replans_past_it_only_from_its_step_on():
    w = Waypoints(waypoint_poses([(1.0, 0.0), (2.0, 0.0)], Pose.from_xyz_rpy(3.0, 0.0, 0.0)))
    assert w.leg_for() == 0 and w.min_pivot() == -1
    w.planned(0, True, 12)
    assert w.leg_for() == 1 and w.leg_for(12) == 1 and w.leg_for(11) == 0 and w.min_pivot() == 12
    w.planned(0, False, 9)  # a replan from before the anchor that ends short of it drops the anchor
    assert w.leg_for() == 0 and w.min_pivot() == -1


def _walk_through(link: InProcessLink, via: list[tuple[float, float]], goal: Pose) -> tuple[NavigationReport, str]:
    """A walk of ``link``'s robot to ``goal`` through the waypoints ``via`` (link closed after), asserted to reach
    the goal; its report and what the navigation said."""
    lines: list[str] = []
    try:
        rep = Navigator(link, NavigationSettings(timeout=120), say=lines.append).walk_to(
            goal, waypoints=waypoint_poses(via, goal))
    finally:
        link.close()
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    return rep, text


def test_a_walk_through_two_waypoints_passes_both_in_one_walk():
    link = InProcessLink(speed=0.2)
    rep, text = _walk_through(link, [(1.5, 0.4), (3.0, -0.3)], Pose.from_xyz_rpy(4.0, 0.0, 0.0))
    assert rep.waypoints == {"done": [0, 1], "remaining": [], "missed": []}, text
    assert rep.walks == 1 and rep.waits == 0, text  # through both without stopping
    assert link.reports[-1]["waypoints"]["done"] == [0, 1]


def test_a_waypoint_in_a_closed_pen_is_missed_with_its_reason_and_the_walk_goes_on(monkeypatch):
    monkeypatch.setattr(test_navigation_loop, "SIGHT", 2.6)  # the pen's far wall is mapped from before it
    rep, text = _walk_through(DiagnosingLink(speed=0.2), [(1.0, 0.3), (3.0, 0.0)], Pose.from_xyz_rpy(1.7, -0.3, 0.0))
    w = rep.waypoints
    assert w["done"] == [0] and w["remaining"] == [] and [m["index"] for m in w["missed"]] == [1], text
    assert w["missed"][0]["reason_code"] == "ENCLOSED" and w["missed"][0]["reason"], text
    assert not rep.unreachable and rep.max_wait_s < 5.0, text  # missed as soon as the map shows it, no long wait
