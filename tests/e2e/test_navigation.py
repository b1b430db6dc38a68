"""Navigation through the real services: a goal beyond the first scan's view is walked in one walk, every
replan stitched, and step control's feedback carries the navigation's progress; a walk through two waypoints
passes both in order."""
from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator

import pytest

from common.model import codec
from common.model.messages import Feet, Pose
from common.walking.navigation_link import NavigationSettings
from common.walking.waypoints import waypoint_poses
from common.walking.zenoh_link import ZenohNavigationLink, walk_to
from tests.e2e.stacks import launched

pytestmark = pytest.mark.serial  # asserts the live loop's waits / answer times: run alone


@pytest.fixture(scope="module")
def stack():
    with launched("navtest", 0.25, "mixed") as up:
        yield up


@contextlib.contextmanager
def _navigation_progress(session) -> Iterator[list[dict]]:
    """The navigation progress that step control's feedback carries, recorded while the block runs."""
    seen: list[dict] = []

    def on_fb(s):
        fb, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
        if fb.get("navigation"):
            seen.append(fb["navigation"])

    sub = session.declare_subscriber("navtest/step_control/feedback", on_fb)
    try:
        yield seen
    finally:
        sub.undeclare()


@pytest.mark.timeout(180)
def test_walks_the_mixed_course_to_a_goal_it_could_not_see(stack):
    launcher, session = stack
    lines: list[str] = []
    with _navigation_progress(session) as seen:
        rep = walk_to(session, "navtest", Pose.from_xyz_rpy(5.0, 0.0, 0.0), settings=NavigationSettings(timeout=120),
                      say=lines.append, stop=threading.Event())
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not (seen and seen[-1]["state"] == "REACHED"):
            time.sleep(0.05)
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    assert "short of the goal" in lines[0] or any("short of the goal" in line for line in lines), \
        f"the first plan reached the goal: it was in view after all\n{text}"
    assert rep.walks == 1, text
    assert rep.stitched >= 1 and rep.refused == 0, text
    assert rep.wait_s <= 0.5, text
    assert seen and seen[-1]["state"] == "REACHED" and seen[-1]["stitched"] == rep.stitched, seen[-3:]
    assert any(s.get("distance_to_go_m") is not None for s in seen)


@pytest.mark.timeout(180)
def test_a_walk_through_two_waypoints_passes_both_and_ends_at_the_goal(stack):
    launcher, session = stack
    lines: list[str] = []
    with _navigation_progress(session) as progress:
        here = _feet(session).center()
        goal = Pose.from_xyz_rpy(here.x + 2.4, here.y, 0.0)
        via = waypoint_poses([(here.x + 0.8, here.y + 0.5), (here.x + 1.6, here.y - 0.4)], goal)
        rep = walk_to(session, "navtest", goal, settings=NavigationSettings(timeout=120), say=lines.append,
                      stop=threading.Event(), waypoints=via)
    seen = [p["waypoints"] for p in progress if p.get("waypoints")]
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    assert rep.waypoints == {"done": [0, 1], "remaining": [], "missed": []}, text
    assert rep.walks == 1, text  # through both without a new walk at either
    passed = [line for line in lines if line.startswith("waypoint ")]
    assert passed[0].startswith("waypoint 0") and passed[1].startswith("waypoint 1"), text
    assert seen and seen[0]["remaining"][:1] == [0] and seen[-1]["done"] == [0, 1], seen[-3:]


def _feet(session) -> Feet:
    link = ZenohNavigationLink(session, "navtest")
    try:
        return link.feet()
    finally:
        link.close()


@pytest.mark.timeout(120)
def test_a_goal_check_of_more_stances_than_one_request_may_carry_answers_every_one(stack):
    """A straight line of candidate stances to a goal 30 m away is longer than planner/check_goal's maxItems:
    long_trail's walk was told 290 x "/goals: value fails 'maxItems'" and found no stance ahead."""
    from common.model.schemas import max_items
    from common.walking.zenoh_link import ZenohNavigationLink

    _launcher, session = stack
    link = ZenohNavigationLink(session, "navtest")
    try:
        start = link.feet()
        most = max_items("planner_check_goal", "goals")
        goals = [Pose.from_xyz_rpy(0.1 * (i + 1), 0.0, 0.0) for i in range(most + 44)]
        verdicts = link.check_goals(start, goals, "3d")
        assert len(verdicts) == len(goals)
        assert not [v for v in verdicts if "maxItems" in v[1]], verdicts[:3]
        assert verdicts[-1][2] == "OFF_MAP", verdicts[-1]  # checked against the map, as the first ones were
    finally:
        link.close()
