"""Compile the planner's numba kernels into numba's on-disk cache, and build the shipped robots' step tables,
so no service start or plan pays for either.

    python -m services.planner.precompile

The first run on a machine compiles and builds (about a minute on 2 cores); later runs load both caches in
about a second. ``scripts/setup.sh`` runs it, so the demo and the tests start warm. The tables go to the shared
cache (``$FOOTSTEP_CACHE_DIR/step_tables``, else the user cache dir), which every namespace and state directory
finds; tables an older version kept in ``STATE/planner/tables`` are copied there first.
"""
from __future__ import annotations

import sys
import time

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.runtime.state import state_root
from common.sim.worlds import make_world, rasterize
from services.planner.heuristic.step_table import adopt_tables, default_cache_dir
from services.planner.planner import Planner
from services.planner.set_loader import record_load_time

SHIPPED = ("thormang3", "small_humanoid", "rtr", "atlas_2d")


def main() -> int:
    t0 = time.perf_counter()
    cache = default_cache_dir()
    copied = adopt_tables(state_root() / "planner" / "tables", cache)
    if copied:
        print(f"precompile: copied {copied} step tables from {state_root() / 'planner' / 'tables'} to {cache}")
    planner = Planner(cache_dir=cache)
    sets = parameter_sets()
    for name in SHIPPED:  # each load builds (or loads) the set's step tables
        if name in sets:
            t = time.perf_counter()
            planner.load(sets[name])
            record_load_time(cache, name, time.perf_counter() - t)
    planner.load(sets["default"])  # the kernels' warm-up and a 2D plan through the compiled search
    terrain = rasterize(make_world("flat"), 0.02, (-1.0, 2.0), (-1.0, 1.0))
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.0, 0.0, 0.0), start=start, max_planning_time=120.0,
                                       first_solution_only=True), terrain)
    if not res.ok:
        print(f"precompile: the 3D plan failed: {res.message}", file=sys.stderr)
        return 1
    print(f"precompile: planner kernels ready in {time.perf_counter() - t0:.1f} s ({res.stats['search_kernel']} search); "
          f"step tables in {cache}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
