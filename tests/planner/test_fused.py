"""The compiled search plans exactly what the Python search plans, for every set it can express.

The two are services/planner/search/fused.py (driver), fused_kernel.py (loop) and fused_expand.py (the stock
plugins' rules, restated in numba) against services/planner/search/ara_star.py over
services/planner/search/environment.py with the plugins of services/planner/plugins/. Which kernel function
restates which plugin: ``fused_model.COMPILED_RULES`` (each plugin's docstring names it too).
"""
from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import pytest

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, StepPlanRequest
from services.planner.planner import Planner
from services.planner.search import fused_kernel
from services.planner.search.ara_star import ARAStar


def run(params, name: str, compiled: bool, terrain, goal, **kw):
    p = params[name].copy()
    p.set("search/compiled", compiled)
    planner = Planner()
    planner.load(p)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), p.get_float("foot/separation"))
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], goal[2], 0.0, 0.0, goal[3]), start=start,
                          max_planning_time=60.0, **kw)
    return planner.plan(req, terrain)


def counted(fn: Callable, loops: dict[str, int], name: str) -> Callable:
    """``fn``, counting its calls in ``loops[name]``."""
    def call(*args, **kw):
        loops[name] += 1
        return fn(*args, **kw)
    return call


def same_plan(a, b) -> None:
    assert a.status == b.status, (a.message, b.message)
    for key in ("expansions", "deferred", "successors_evaluated", "placements_computed", "search_status"):
        assert a.stats[key] == b.stats[key], key
    assert a.stats["final_epsilon"] == pytest.approx(b.stats["final_epsilon"], abs=1e-9)
    pa = np.array([s.foot.pose.position for s in a.plan.steps])
    pb = np.array([s.foot.pose.position for s in b.plan.steps])
    assert [s.foot.leg for s in a.plan.steps] == [s.foot.leg for s in b.plan.steps]
    np.testing.assert_allclose(pa, pb, atol=1e-9)
    assert a.plan.cost == pytest.approx(b.plan.cost, abs=1e-9)


@pytest.mark.parametrize("name,scenario,kw", [
    ("default", "stairs", {"max_expansions": 1500}),  # upper body against the terrain, swing clearance, climbing
    ("default", "turn_180", {"max_expansions": 1500}),  # closing steps (the goal is within reach at once)
    ("rtr", "turn_180", {"max_expansions": 600}),  # terrain-free reachability before placement
    ("thormang3", "stairs", {"max_expansions": 600}),  # the boundary cost's risk and limits
    ("small_humanoid", "turn_180", {"max_expansions": 600, "max_steps": 14}),  # step bound and depth limit
    ("atlas_2d", "l_corridor", {"max_expansions": 800, "mode": "2d"}),  # sole, centre and body occupancy grids
])
def test_compiled_search_matches_python_search_on_scanned_maps(params, scanned_maps, monkeypatch, name, scenario,
                                                               kw):
    """``fused_kernel.improve`` (and the expansion it runs) plans as ``ARAStar._improve`` over the plugins: each
    run counts which of the two loops it really ran."""
    world, terrain = scanned_maps(scenario)
    gx, gy, gyaw = world.goal
    goal = (gx, gy, float(world.height(np.array([gx]), np.array([gy]))[0]), gyaw)
    loops = {"compiled": 0, "python": 0}
    monkeypatch.setattr(fused_kernel, "improve", counted(fused_kernel.improve, loops, "compiled"))
    monkeypatch.setattr(ARAStar, "_improve", counted(ARAStar._improve, loops, "python"))
    py = run(params, name, False, terrain, goal, **kw)
    python_loops = loops["python"]
    assert python_loops > 0 and loops["compiled"] == 0
    fused = run(params, name, True, terrain, goal, **kw)
    assert loops["compiled"] > 0 and loops["python"] == python_loops
    assert fused.stats["search_kernel"] == "compiled"
    assert py.stats["search_kernel"].startswith("python")
    assert py.stats["expansions"] > 100
    if name in ("thormang3", "small_humanoid"):  # 2 cm steps on a 1 cm lattice: epsilon > 1 defers states
        assert py.stats["deferred"] > 0  # (atlas's 4 cm steps from a 2 cm lattice mostly keep to every other cell)
    same_plan(py, fused)


def test_a_set_the_kernel_cannot_express_says_why_and_still_plans(params, flat_map):
    p = params["default"].copy()
    p.data["plugin_set"] = "classic"
    planner = Planner()
    planner.load(p)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.5, 0.0, 0.0), start=start, max_planning_time=5.0,
                                       first_solution_only=True), flat_map)
    assert res.ok, res.message
    assert res.stats["search_kernel"].startswith("python: plugin 'euclidean_heuristic'")


def test_compiled_search_is_cancelled_and_keeps_its_best_plan(params, scanned_maps):
    """A cancel from another thread ends a long compiled search within a kernel chunk, with the plan so far."""
    world, terrain = scanned_maps("l_corridor")  # epsilon 1 takes seconds: the cancel comes first
    gx, gy, gyaw = world.goal
    planner = Planner()
    planner.load(params["default"])
    cancel = threading.Event()
    first = threading.Event()
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start, max_planning_time=60.0)
    timer = threading.Timer(0.0, lambda: first.wait(30) and cancel.set())
    timer.start()
    try:
        res = planner.plan(req, terrain, cancel=cancel, on_solution=lambda plan, info: first.set())
    finally:
        timer.cancel()
    assert res.status == ErrorCode.CANCELLED, res.message
    assert res.plan is not None and res.plan.steps
    assert res.stats["search_kernel"] == "compiled"
    assert res.stats["planning_time"] < 30.0


def test_start_feet_off_the_map_plan_the_same_in_both_searches(params):
    """The region reaches past the map round start feet standing off its edge: the placement store covers it (it
    once indexed outside its arrays there: silently wrong in numpy, undefined in the compiled search)."""
    from common.sim.worlds import make_world, rasterize
    terrain = rasterize(make_world("flat"), 0.02, (0.0, 3.0), (-1.0, 1.0))
    start = Feet.from_pose(Pose.from_xyz_rpy(-0.25, 0.0, 0.0), 0.22)
    out = []
    for compiled in (False, True):
        p = params["default"].copy()
        p.set("search/compiled", compiled)
        planner = Planner()
        planner.load(p)
        out.append(planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.5, 0.0, 0.0), start=start,
                                                max_planning_time=30.0, max_expansions=400), terrain))
    assert out[0].ok, out[0].message
    assert all(s.foot.pose.x > -0.05 for s in out[0].plan.steps)  # every foothold on the map
    same_plan(*out)


def test_compiled_search_matches_python_search_in_2d(params):
    """2D mode on the floor (no map): the flat placements the kernel writes itself are the terrain model's."""
    out = [run(params, "default", compiled, None, (1.5, 1.0, 0.0, 1.2), mode="2d", max_expansions=800)
           for compiled in (False, True)]
    assert out[1].stats["search_kernel"] == "compiled"
    assert out[0].stats["expansions"] > 100
    same_plan(*out)
