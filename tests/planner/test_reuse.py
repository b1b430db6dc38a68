"""A planner keeps its placements from request to request, and a changed map never gives a stale answer."""
from __future__ import annotations

import numpy as np

from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from services.planner.planner import Planner


def steps_of(res):
    return [(s.foot.leg, round(float(s.foot.pose.x), 3), round(float(s.foot.pose.y), 3),
             round(float(s.foot.pose.z), 3)) for s in res.plan.steps]


def test_placements_are_reused_and_changed_tiles_placed_again(params, tmp_path):
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(3.5, 0.0, 0.0), start=start, max_planning_time=1.0,
                          first_solution_only=True)
    terrain = rasterize(World([ground()]), 0.02, (-1.5, 4.0), (-2.0, 2.0))
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    first = planner.plan(req, terrain)
    again = planner.plan(req, terrain)
    assert first.ok and again.ok
    assert first.stats["placements_computed"] > 0
    assert again.stats["placements_reused"] > first.stats["placements_reused"]
    assert again.stats["placements_computed"] < first.stats["placements_computed"]
    assert steps_of(again) == steps_of(first)

    # a block appears near the goal (a newer version of the same map): only the cells near its tiles are placed
    # again, and the plan is the one a planner that never saw the old map makes
    changed = terrain.copy()
    block = rasterize(World([ground(), box((3.0, 0.0, 0.075), (0.4, 1.2, 0.15))]), 0.02, (-1.5, 4.0), (-2.0, 2.0))
    rows, cols = np.nonzero(np.abs(block.height - changed.height) > 1e-6)
    changed.height[rows, cols] = block.height[rows, cols]
    changed.normal[rows, cols] = block.normal[rows, cols]
    changed.mark_cells_changed(rows, cols)
    after = planner.plan(req, changed)
    fresh = Planner(cache_dir=tmp_path)
    fresh.load(params["default"])
    reference = fresh.plan(req, changed)
    assert after.ok and reference.ok
    assert 0 < after.stats["placements_computed"] < reference.stats["placements_computed"]
    assert steps_of(after) == steps_of(reference)
    assert steps_of(after) != steps_of(first)
