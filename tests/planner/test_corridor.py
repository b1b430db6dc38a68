"""The L corridor's first plan walks like a person: forward down the first leg, a turn at the corner, forward
down the second, within a step bound derived from the robot's reach (issue 10)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common.model.messages import Pose, StepPlanRequest
from services.planner.planner import Planner

CORNER_X, HALF = 2.3, 0.8  # the inner corner of the turn and half the corridor's width (common/sim/worlds.py)


def step_bound(params, goal: tuple[float, float, float]) -> int:
    """Steps a forward walk needs at most: the centre line's length over the longest forward step, the quarter
    turn over the yaw one step pair can turn, and one closing step beside the last foot."""
    x_max = max(params.get_floats("step_range/x"))
    lo, hi = params.get_floats("step_range/yaw")
    centre = math.hypot(goal[0], 0.0) + math.hypot(0.0, goal[1])  # along the first leg, then down the second
    turn = abs(goal[2])
    return math.ceil(centre / x_max) + math.ceil(turn / (hi - lo)) + 1


def step_motion(plan) -> list[tuple[float, float]]:
    """Per step, how far the swing foot moves (forward, sideways) in the frame of the foot it stands on."""
    last = {leg: plan.start[leg].pose for leg in ("left", "right")}
    out = []
    for s in plan.steps:
        stance = last["right" if s.foot.leg == "left" else "left"]
        before, after = last[s.foot.leg], s.foot.pose
        dx, dy = after.x - before.x, after.y - before.y
        c, sn = math.cos(stance.yaw), math.sin(stance.yaw)
        out.append((c * dx + sn * dy, -sn * dx + c * dy))
        last[s.foot.leg] = after
    return out


@pytest.mark.parametrize("name", ["default", "atlas_2d"])
def test_first_corridor_plan_walks_forward_turns_and_walks_on(name, params, scanned_maps, start_feet):
    """In 3D the walls block the upper body as terrain; in 2D as the body-level occupancy grid."""
    world, terrain = scanned_maps("l_corridor")
    gx, gy, gyaw = world.goal
    planner = Planner()
    planner.load(params[name])
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start_feet,
                          max_planning_time=5.0, first_solution_only=True, mode="2d" if name == "atlas_2d" else "3d")
    res = planner.plan(req, terrain)
    assert res.ok, (res.status, res.message)
    steps = res.plan.steps
    bound = step_bound(params[name], world.goal)
    assert len(steps) <= bound, f"{len(steps)} steps, more than the {bound} a forward walk needs"
    motion = step_motion(res.plan)
    sideways = [i for i, (f, s) in enumerate(motion) if abs(s) > abs(f) and abs(s) > 0.05]
    forward = [i for i, (f, _) in enumerate(motion) if f > 0.1]
    assert len(sideways) <= 2, f"steps {sideways} of {len(steps)} move mostly sideways"
    assert len(forward) >= 0.75 * len(steps), f"only {len(forward)} of {len(steps)} steps advance"
    yaw = np.array([s.foot.pose.yaw for s in steps])
    x = np.array([s.foot.pose.x for s in steps])
    y = np.array([s.foot.pose.y for s in steps])
    first_leg = x < CORNER_X - HALF
    second_leg = y < -2 * HALF
    assert first_leg.any() and second_leg.any()
    assert np.abs(yaw[first_leg]).max() < 0.5, "the robot turns before it reaches the corner"
    assert np.abs(yaw[second_leg] - gyaw).max() < 0.5, "the robot does not face along the second leg"
