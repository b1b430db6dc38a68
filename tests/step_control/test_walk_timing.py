"""A simulated walk takes as long as the plan said (its total_duration, scaled by the speed factor), and the
feedback tells the time to the goal and the time still to go."""
from __future__ import annotations

import time

import pytest

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world, rasterize
from services.planner.planner import Planner
from services.step_control.executor_params import ExecutorParams
from tests.step_control.sc_helpers import simulated


@pytest.fixture(scope="module")
def planned():
    planner = Planner()
    planner.load(parameter_sets()["default"])
    terrain = rasterize(make_world("flat"), 0.02, (-1.5, 4.5), (-2.0, 2.0))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=Feet.from_pose(Pose(), 0.22)),
                       terrain)
    assert res.ok, res.message
    assert res.plan.total_duration == pytest.approx(sum(s.step_duration for s in res.plan.steps))
    return res.plan


@pytest.mark.serial
@pytest.mark.parametrize("speed", [1.0, 0.5])
def test_a_simulated_walk_takes_the_plans_duration(planned, executors, speed):
    ex = executors(simulated(speed_factor=speed), ExecutorParams())
    expected = planned.total_duration * speed
    ex.execute(planned)
    t0 = time.monotonic()  # the walk began (the plan is checked and queued; the first step is on its way)
    first = ex.feedback().timing
    assert first["estimated_total_s"] == pytest.approx(expected, rel=0.05)
    mid = ex.wait_for(lambda f: f.last_performed >= len(planned.steps) // 2, 3 * expected)
    end = ex.wait_for(lambda f: f.state == "FINISHED", 3 * expected)
    wall = time.monotonic() - t0
    assert wall == pytest.approx(expected, rel=0.05), (wall, expected)
    assert 0 < mid.timing["remaining_s"] < first["remaining_s"]
    assert mid.timing["estimated_total_s"] == pytest.approx(expected, rel=0.05)
    assert end.timing["remaining_s"] == 0.0 and end.timing["elapsed_s"] == pytest.approx(wall, rel=0.05)
