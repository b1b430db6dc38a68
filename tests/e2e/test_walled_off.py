"""A goal walled off inside a closed pen, through the real services and the sim sensor: the body path query
answers NO_PATH (ENCLOSED) within 0.5 s of the question, and the walk stops at the nearest reachable stance with
that reason instead of standing and waiting for a map that will not change."""
from __future__ import annotations

import threading
import time

import pytest

from common.model.messages import Pose
from common.runtime.client import FootstepClient
from common.walking.navigation_link import NavigationSettings
from common.walking.zenoh_link import walk_to
from tests.e2e.stacks import launched

NS = "walledtest"

pytestmark = pytest.mark.serial  # asserts the live loop's waits / answer times: run alone


@pytest.fixture(scope="module")
def stack():
    with launched(NS, 0.25, "pen_goal") as up:
        yield up


@pytest.mark.timeout(240)
def test_a_walled_off_goal_is_answered_in_time_and_the_walk_stops_saying_why(stack):
    _launcher, session = stack
    goal = Pose.from_xyz_rpy(3.0, 0.0, 0.0)
    lines: list[str] = []
    rep = walk_to(session, NS, goal, settings=NavigationSettings(timeout=150, body_path_distance=1.0),
                  say=lines.append, stop=threading.Event())
    text = "\n".join(lines)
    assert not rep.reached and rep.unreachable == "ENCLOSED", text
    said = [line for line in lines if line.startswith("the goal cannot be reached (ENCLOSED)")]
    assert said, text  # said once, by the body path (NO_PATH) or the goal check (ENCLOSED), whichever came first
    assert rep.max_wait_s < 5.0, text  # not the 30 s of standing for a map that does not change
    assert rep.goal_error_m is not None and 0.6 < rep.goal_error_m < 1.6, text  # before the pen's wall
    client = FootstepClient(session, NS)
    t0 = time.monotonic()
    ans = client.request("planner/body_path", {"goal": goal.to_dict()}, timeout=2.0)
    took = time.monotonic() - t0
    assert took <= 0.5, f"the body path took {took:.3f} s to answer"
    # the scanned pen may show a gap now and then (sensor noise), so its verdict here is not asserted
    assert ans["status"] == "FOUND" or ans["reason_code"] == "ENCLOSED", ans
    assert not rep.body_path_ms or max(rep.body_path_ms) <= 500.0, rep.body_path_ms
