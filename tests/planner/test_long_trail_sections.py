"""The default robot can walk every stretch of ``long_trail``: each feature and each corner between its walls has a
plan on the exact ground truth (so a walk that fails there fails for the loop's reasons, not the course's)."""
from __future__ import annotations

import math

import pytest

from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import make_world, rasterize

UP, DOWN = math.pi / 2, -math.pi / 2
SECTIONS = {  # start and goal feet centre (x, y, yaw)
    "pitch_ramp": ((0.0, 0.0, 0.0), (6.5, 0.0, 0.0)),
    "corner_left_1": ((7.5, 0.0, 0.0), (10.0, 2.5, UP)),
    "chevrons": ((10.0, 1.5, UP), (10.0, 6.3, UP)),
    "corner_right_1": ((10.0, 5.5, UP), (12.5, 8.0, 0.0)),
    "stair": ((11.5, 8.0, 0.0), (17.5, 8.0, 0.0)),
    "corner_right_2": ((17.5, 8.0, 0.0), (20.0, 6.3, DOWN)),
    "stepping_stones": ((20.0, 6.5, DOWN), (20.0, 2.5, DOWN)),
    "chevron": ((21.5, 0.0, 0.0), (28.0, 0.0, 0.0)),
    "corner_left_2": ((27.5, 0.0, 0.0), (30.0, 2.5, UP)),
    "goal": ((30.0, 1.5, UP), (30.0, 4.0, UP)),
}


@pytest.fixture(scope="module")
def world():
    return make_world("long_trail")


@pytest.mark.parametrize("name", SECTIONS)
def test_every_stretch_of_long_trail_has_a_plan_on_the_ground_truth(planner, params, world, name):
    (sx, sy, syaw), (gx, gy, gyaw) = SECTIONS[name]
    terrain = rasterize(world, 0.02, (min(sx, gx) - 2.0, max(sx, gx) + 2.0), (min(sy, gy) - 2.0, max(sy, gy) + 2.0))
    start = Feet.from_pose(Pose.from_xyz_rpy(sx, sy, float(world.height(sx, sy)), yaw=syaw),
                           params["default"].get_float("foot/separation", 0.22))
    goal = Pose.from_xyz_rpy(gx, gy, float(world.height(gx, gy)), yaw=gyaw)
    res = planner.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=10.0, first_solution_only=True),
                       terrain)
    assert res.ok, f"{name}: {res.status.value}: {res.message}"
    assert len(res.plan.steps) >= 4
