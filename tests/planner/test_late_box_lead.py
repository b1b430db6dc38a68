"""The late-box worlds are fair: a box appears at least one step plus the map's latency budget (README, "Real
robots": the sensor's frame, fusion, the planner taking the new version and step control's check) before the first
step it can block starts, on the walk the planner makes to the goal through the world without the box. A box
published later than that could not be avoided by a real robot either."""
from __future__ import annotations

import pytest

from benchmarks.walk_judge import overlaps
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world, rasterize, rectangle
from services.planner.planner import Planner

MAP_LATENCY_BUDGET_S = 0.6  # s: a box's appearance to the check verdict that rejects the steps on it (README)
SPEED = 0.5                 # the perturbed benchmark's simulated step time / step_duration


@pytest.mark.parametrize("name", ["flat_late_box", "mixed_late_box"])
def test_a_late_box_leaves_a_step_plus_the_latency_budget_before_the_first_step_it_blocks(name):
    params = parameter_sets()["default"]
    world = make_world(name)
    late = world.late[0]
    planner = Planner()
    planner.load(params)
    terrain = rasterize(world, 0.02, (-1.0, 6.0), (-1.5, 1.5))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=Feet.from_pose(Pose(), 0.22),
                                       max_planning_time=10.0), terrain)
    assert res.ok, res.message
    foot = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
    grown = rectangle(late.xy[0], late.xy[1], late.size[0], late.size[1] + 2 * late.jitter, late.yaw)
    blocked = [s.index for s in res.plan.steps
               if overlaps(rectangle(s.foot.pose.x, s.foot.pose.y, foot[0], foot[1], s.foot.pose.yaw), grown)]
    assert blocked, "the box is on the walk's path"
    first = blocked[0]
    appears_after = late.after_steps - 1  # the step whose landing makes the box appear (landings count from 1)
    lead = sum(SPEED * s.step_duration for s in res.plan.steps if appears_after < s.index < first)
    period = SPEED * max(s.step_duration for s in res.plan.steps)
    assert lead >= period + MAP_LATENCY_BUDGET_S, (first, appears_after, lead)
