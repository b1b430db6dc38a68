"""Swing trajectories: the swept-sole rule, its compiled kernels, and plans whose swings clear the world."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.swing import resample, sole_points, sweep
from common.model.messages import Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from services.planner.placement.feet_poses import feet_from_pose
from services.planner.plugins import swing_clearance
from services.planner.plugins.swing import swing_profile
from services.terrain.build import build_map_from_scans

FOOT = (0.26, 0.14)


def fused(world: World, stops: list[float] = (0.0,)):
    """The world's map fused from simulated scans at ``stops`` along x (facing +x)."""
    return build_map_from_scans(world, [(x, 0.0, 0.0, 0.0) for x in stops])


def plan_to(planner, terrain, x: float, y: float = 0.0, budget: float = 10.0):
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(x, y, 0.0), start=start(planner),
                                       max_planning_time=budget), terrain)
    assert res.ok, res.message
    return res.plan


def start(planner):
    from common.model.messages import Feet
    return Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), planner.params.get_float("foot/separation"))


def sweeps(world, terrain, plan):
    last = {"left": plan.start.left.pose, "right": plan.start.right.pose}
    out = []
    for s in plan.steps:
        before = last[s.foot.leg]
        last[s.foot.leg] = s.foot.pose
        out.append((s, before, sweep(world, terrain, s.swing_path, before.yaw, s.foot.pose.yaw, sole_points(FOOT))))
    return out


@pytest.fixture(scope="module")
def bar_world() -> World:
    """Flat ground with a 20 cm bar, 4 cm deep, across the path at x = 0.6."""
    return World([ground(), box((0.6, 0.0, 0.10), (0.04, 3.0, 0.20))], "bar")


def test_compiled_swing_rule_matches_its_numpy_reference(bar_world):
    g = swing_clearance.clearance_grid(fused(bar_world), (-0.5, -0.6), (1.5, 0.6), FOOT)
    rng = np.random.default_rng(3)
    x1, y1, yaw1 = rng.uniform(0.0, 1.2, 200), rng.uniform(-0.4, 0.4, 200), rng.uniform(-0.6, 0.6, 200)
    x0, y0, yaw0 = 0.3, 0.1, 0.2
    tops = [g.tops(x0, y0, yaw0, a, b, c) for a, b, c in zip(x1, y1, yaw1)]
    for t, a, b, c in zip(tops[:40], x1, y1, yaw1):
        np.testing.assert_array_equal(t, swing_clearance.sole_tops_reference(g, x0, y0, yaw0, a, b, c))
    top = np.array([t.max() for t in tops])
    bound = g.swept_bound(x0, y0, yaw0, x1, y1, yaw1)
    np.testing.assert_array_equal(bound, swing_clearance.swept_bound_reference(g, x0, y0, yaw0, x1, y1, yaw1))
    assert (bound >= top).all()  # the search's bound never says less than the rule
    limit = rng.uniform(0.0, 0.25, 200)
    within = g.within(x0, y0, yaw0, x1, y1, yaw1, limit)
    np.testing.assert_array_equal(within, swing_clearance.swept_within_reference(g, x0, y0, yaw0, x1, y1, yaw1,
                                                                                   limit))
    np.testing.assert_array_equal(within, top <= limit)
    assert top.max() > 0.19 and not within.all() and within.any()


def test_unknown_cells_count_as_obstacles():
    from common.sim.worlds import rasterize
    t = rasterize(World([ground()], "flat"), 0.02, (-1.0, 2.0), (-1.0, 1.0))
    t.height[40:60, 70:72] = np.nan  # a strip the scans missed, beside known ground
    t.height[:, 100:] = np.nan       # and everything beyond x = 1.0
    g = swing_clearance.clearance_grid(t, (-0.5, -0.5), (1.5, 0.5), FOOT)
    assert g.tops(0.0, 0.0, 0.0, 0.8, 0.0, 0.0).max() == pytest.approx(0.0, abs=1e-6)  # as high as the ground by it
    assert np.isinf(g.tops(1.0, 0.0, 0.0, 1.4, 0.0, 0.0).max())  # no ground known near: no swing clears it


def test_profile_rises_only_over_what_lies_between():
    tops = np.zeros(21)
    tops[12:14] = 0.20
    pts = swing_profile(tops, 0.0, 0.0, 0.05)
    assert 3 <= len(pts) <= 4
    assert pts[0] == (0.0, 0.05) and pts[-1] == (1.0, 0.05)
    s = np.linspace(0.0, 1.0, 21)
    z = np.interp(s, [p[0] for p in pts], [p[1] for p in pts])
    assert (z >= tops + 0.05 - 1e-9).all()
    assert max(p[1] for p in pts) == pytest.approx(0.25)
    assert swing_profile(np.zeros(15), 0.0, 0.0, 0.05) == [(0.0, 0.05), (1.0, 0.05)]
    assert swing_profile(tops, 0.0, 0.0, 0.05, max_waypoints=2) == [(0.0, 0.25), (1.0, 0.25)]


def test_a_swing_clears_a_bar_between_two_footholds_on_a_fused_map(planner, bar_world):
    terrain = fused(bar_world)
    plan = plan_to(planner, terrain, 1.3)
    over = [(s, f) for s, before, f in sweeps(bar_world, terrain, plan)
            if min(before.x, s.foot.pose.x) < 0.6 < max(before.x, s.foot.pose.x)]
    assert len(over) == 2  # each foot steps over the bar once
    for s, f in over:
        assert len(s.swing_path) in (4, 5, 6) and s.swing_path[0][:2] != s.swing_path[-1][:2]
        assert f["gap"].min() >= 0.03  # the sole clears the world itself, not only the map
        top = max(p[2] for p in s.swing_path)
        assert top >= 0.25 and s.swing_height == pytest.approx(top - max(s.swing_path[0][2], s.swing_path[-1][2]))
        pts = resample(np.array(s.swing_path[1:-1]))
        over = pts[np.abs(pts[:, 0] - 0.6) <= 0.02 + FOOT[0] / 2]  # the sole (nearly straight ahead) above the bar
        assert len(over) and over[:, 2].min() >= 0.25  # over the bar's 20 cm by at least 5 cm


def test_flat_ground_swings_stay_low(planner):
    world = World([ground()], "flat")
    terrain = fused(world, [0.0, 1.5])
    plan = plan_to(planner, terrain, 2.5)
    figures = [f for _, _, f in sweeps(world, terrain, plan)]
    assert all(f["apex"] <= 0.06 for f in figures if f["known"])
    assert sum(f["known"] for f in figures) >= len(figures) // 2
    assert all(s.swing_height <= 0.06 for s in plan.steps)
    assert min(f["gap"].min() for f in figures) >= 0.03


def test_the_search_rejects_a_step_no_allowed_swing_clears(params):
    """A 50 cm bar needs a 55 cm swing over the higher foothold: over atlas's 35 cm limit, within 60 cm."""
    from services.planner.core.state import FootPose, StepBatch
    from services.planner.planner import Planner
    world = World([ground(), box((0.6, 0.0, 0.25), (0.04, 3.0, 0.5))], "high_bar")
    terrain = build_map_from_scans(world, [(0.0, 0.0, 0.0, 0.0), (1.4, 0.0, np.pi, 0.0)])
    one = lambda v: np.array([v], float)
    kept = []
    for limit in (0.35, 0.6):
        p = params["default"].copy()
        p.set("step/max_swing_height", limit)
        planner = Planner()
        planner.load(p)
        env = planner.environment(start(planner), start(planner), terrain)
        stance, before = FootPose(1, 0.45, -0.11), FootPose(0, 0.30, 0.11)
        b = StepBatch.build(0, stance, before, one(0.80), one(0.11), one(0.0), one(0.0), one(0.0), one(0.0))
        kept.append(len(env.evaluate(b)))
        near = StepBatch.build(0, stance, before, one(0.40), one(0.11), one(0.0), one(0.0), one(0.0), one(0.0))
        assert len(env.evaluate(near)) == 1  # short of the bar: nothing to swing over
    assert kept == [0, 1]


def test_the_planner_walks_round_a_bar_no_allowed_swing_clears(planner):
    world = World([ground(), box((0.6, -0.75, 0.25), (0.04, 1.5, 0.5))], "high_bar")  # y from -1.5 to 0
    terrain = fused(world, [0.0, 1.5])
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.6, 0.4, 0.0), start=start(planner),
                                       max_planning_time=10.0), terrain)
    assert res.ok, res.message
    crossing = [(s, before, f) for s, before, f in sweeps(world, terrain, res.plan)
                if min(before.x, s.foot.pose.x) < 0.6 < max(before.x, s.foot.pose.x)]
    assert len(crossing) == 2 and all(s.valid for s in res.plan.steps)
    for s, before, f in crossing:  # where the sole's centre passes x = 0.6, it is past the bar's end
        xs, ys = (before.x, s.foot.pose.x), (before.y, s.foot.pose.y)
        y = np.interp(0.6, xs if xs[0] < xs[1] else xs[::-1], ys if xs[0] < xs[1] else ys[::-1])
        assert y > 0.07 and f["gap"].min() >= 0.03
        assert max(p[2] for p in s.swing_path) < 0.35


def test_the_swing_benchmark_runs_and_ends_on_its_json_line(capsys):
    import json

    from benchmarks import swing as bench
    assert bench.main(["--quick"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    got = json.loads(lines[-1])["courses"]["chevron_hurdle"]
    assert {"steps", "swing_collisions", "min_clearance_m", "flat_apex_m", "added_ms", "plan_duration_s"} <= set(got)
    assert got["steps"] > 0 and got["swing_collisions"] == 0 and got["min_clearance_m"] >= 0.03
    assert set(got["added_ms"]) == {"median", "p95"} and got["plan_duration_s"] > 0
    assert any(line.startswith("chevron_hurdle  default") for line in lines)


def test_a_foot_standing_a_centimetre_from_a_wall_can_lift_off_and_step_back(planner):
    """The swing rule reads the sole itself where the foot stands (its placement judged that column), so toes a
    centimetre from a 0.5 m wall do not make every first step need a half-metre swing: the robot backs away."""
    world = World([ground(), box((3.0, 0.0, 0.25), (0.1, 1.4, 0.5))], "wall_ahead")  # face at x = 2.95
    terrain = rasterize(world, 0.02, (0.5, 4.0), (-1.5, 1.5))
    sole = planner.params.get_float("foot/size/x", 0.26)
    start_feet = feet_from_pose(Pose.from_xyz_rpy(2.95 - 0.5 * sole - 0.01, 0.0, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.2, 0.0, 0.0, yaw=np.pi), start=start_feet,
                                       max_planning_time=3.0, first_solution_only=True), terrain)
    assert res.ok, res.message
    assert all(s.valid for s in res.plan.steps)
    assert all(max(p[2] for p in s.swing_path) < 0.35 for s in res.plan.steps)
