"""Compile the planner's numba kernels into numba's on-disk cache, so no service start or plan pays for it.

    python -m services.planner.precompile

The first run on a machine compiles (about 20-30 s on 2 cores); later runs load the cache in well under a
second. ``scripts/setup.sh`` runs it, so the demo and the tests start from a warm cache.
"""
from __future__ import annotations

import sys
import time

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world, rasterize
from services.planner.planner import Planner


def main() -> int:
    t0 = time.perf_counter()
    planner = Planner()
    planner.load(parameter_sets()["default"])  # the kernels' warm-up and a 2D plan through the compiled search
    terrain = rasterize(make_world("flat"), 0.02, (-1.0, 2.0), (-1.0, 1.0))
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.0, 0.0, 0.0), start=start, max_planning_time=120.0,
                                       first_solution_only=True), terrain)
    if not res.ok:
        print(f"precompile: the 3D plan failed: {res.message}", file=sys.stderr)
        return 1
    print(f"precompile: planner kernels ready in {time.perf_counter() - t0:.1f} s ({res.stats['search_kernel']} search)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
