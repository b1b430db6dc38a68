"""The robot-aware heuristic never exceeds the exact cost-to-go, and proven_optimal says only what is proven."""
from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import World, ground, rasterize
from services.planner.planner import Planner


def exact_optimum(env, stance, swing, max_expansions=30000):
    """Uniform-cost search over two-foot states (placed foot, the foot before it): the search graph without
    the single-foot state merging, so its costs are exact. Returns the optimal sequence of (state, parent, g)."""
    start = (env.start_key, -1)
    best = {start: 0.0}
    back = {start: None}
    heap = [(0.0, start)]
    n = 0
    while heap:
        g, pair = heapq.heappop(heap)
        if g > best.get(pair, math.inf) + 1e-12:
            continue
        s, p = pair
        if s == env.size:
            path = []
            while pair is not None:
                path.append((pair[0], pair[1], best[pair]))
                pair = back[pair]
            return path[::-1]
        n += 1
        assert n <= max_expansions, "instance too large for the exhaustive search"
        keys, cost, _, _ = env.expand(s, p, 0)
        for k, c in zip(keys.tolist(), cost.tolist()):
            nxt = (k, s)
            if g + c < best.get(nxt, math.inf) - 1e-12:
                best[nxt] = g + c
                back[nxt] = pair
                heapq.heappush(heap, (g + c, nxt))
    raise AssertionError("no path")


def assert_below_cost_to_go(env, path) -> int:
    """Assert the heuristic at every placed foot of ``path`` (exact_optimum's) is at most the exact cost still to
    pay; returns how many feet were checked."""
    total = path[-1][2]
    checked = 0
    for (s, _p, _g), (t, _, g_t) in zip(path[:-1], path[1:]):
        if t >= env.size:
            continue
        foot, stance = env.pose(t), env.pose(s)
        h = env.heuristic(foot.leg, np.array([foot.x]), np.array([foot.y]), np.array([foot.z]),
                          np.array([foot.yaw]), stance)[0]
        assert h <= total - g_t + 1e-9, (h, total - g_t)
        checked += 1
    return checked


@pytest.fixture(scope="module")
def flat():
    return rasterize(World([ground()]), 0.02, (-1.5, 2.0), (-1.5, 1.5))


# share: how much of the exact cost-to-go the bound covers at the first placed foot (the coarse table alone, before
# the lattice table, covered 0.90, 0.41, 0.89, 0.77 and 0.75 of the first five). start_yaw turns the whole instance
# (goal position in world axes, goal yaw relative to the start's): the lattice table is then looked up a quarter
# or half turn round, and for the right goal foot mirrored as well
def small_instance(params):
    """The default set on a small instance: a coarse step set and 16 yaw bins keep the two-foot state space
    exhaustible."""
    ps = params["default"].copy()
    for key, value in (("search/region_margin", 0.3), ("step_range/sampling", 0.1),
                       ("collision_check/num_angle_bins", 16), ("informed_heuristic/table/radius", 0.8)):
        ps.set(key, value)
    return ps


@pytest.mark.parametrize("goal, share, start_yaw",
                         [((0.3, 0.0, 0.0), 0.95, 0.0), ((0.0, 0.0, 0.4), 0.45, 0.0), ((0.0, 0.15, 0.0), 0.97, 0.0),
                          ((0.0, 0.0, -0.5), 0.90, 0.0), ((0.15, -0.1, 0.2), 0.90, 0.0),
                          ((0.0, 0.3, 0.0), 0.95, 0.0), ((-0.3, 0.15, 0.0), 0.85, math.pi / 2),
                          ((-0.3, 0.0, 0.0), 0.95, math.pi)],
                         ids=["forward", "turn", "sidestep", "turn_right_off_bin", "diagonal_off_bin", "sidestep_two",
                              "facing_left", "facing_back"])
def test_heuristic_never_exceeds_the_exact_cost_to_go(params, flat, goal, share, start_yaw, tmp_path):
    ps = small_instance(params)
    planner = Planner(cache_dir=tmp_path)
    planner.load(ps)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, start_yaw), 0.22)
    goal_feet = Feet.from_pose(Pose.from_xyz_rpy(goal[0], goal[1], 0.0, 0.0, 0.0, start_yaw + goal[2]), 0.22)
    env = planner.environment(start, goal_feet, flat, heuristics=True)
    env.ctx.goal_poses = tuple(env.ctx.goal_poses)
    # goal yaws a quarter turn from +x use the lattice table (the others the coarse table alone)
    on_class = abs(math.remainder(start_yaw + goal[2], math.pi / 2)) < math.pi / 16
    assert (None not in env.p.heuristics[0].lattice_tables) == on_class
    assert env.heuristic_admissible()
    path = exact_optimum(env, env.start_stance, env.start_swing, 60000)
    total = path[-1][2]
    assert assert_below_cost_to_go(env, path) >= 1
    # the heuristic is informative, not zero: at the first placed foot it covers most of the cost
    first = path[1]
    f, st = env.pose(first[0]), env.pose(path[0][0])
    h1 = env.heuristic(f.leg, np.array([f.x]), np.array([f.y]), np.array([f.z]), np.array([f.yaw]), st)[0]
    assert h1 >= share * (total - first[2]), h1 / (total - first[2])


@pytest.mark.parametrize("goal, tol_xy", [((0.45, 0.0, 0.0), 0.16), ((0.0, 0.3, 0.0), 0.12), ((0.3, 0.0, 0.0), 0.03)],
                         ids=["forward_loose", "sidestep_loose", "forward_tight"])
def test_a_goal_tolerance_of_its_own_is_admissible_without_building_a_table(params, flat, goal, tol_xy, tmp_path,
                                                                              monkeypatch):
    """A request's own goal tolerance gets tables derived from those the load built (a looser one widened by a
    minimum over target shifts), in a fraction of a second instead of a new breadth-first search."""
    from services.planner.heuristic import step_table, table_cache
    monkeypatch.setattr(table_cache, "_TABLES", {})
    ps = small_instance(params)
    planner = Planner(cache_dir=tmp_path)
    planner.load(ps)

    def refuse(spec):
        raise AssertionError("a request built a step table")
    monkeypatch.setattr(step_table, "compute", refuse)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    goal_feet = Feet.from_pose(Pose.from_xyz_rpy(goal[0], goal[1], 0.0, 0.0, 0.0, goal[2]), 0.22)
    env = planner.environment(start, goal_feet, flat, heuristics=True)
    env.ctx.goal_poses = tuple(env.ctx.goal_poses)
    plug = env.p.heuristics[0]
    env.tol_xy = tol_xy
    env.ctx.cache["goal_tolerance"] = (tol_xy, env.tol_yaw)
    plug.prepare(env.ctx)
    assert plug.table.spec.tol_xy == tol_xy and all(t is not None and t[0].spec.tol_xy == tol_xy
                                                    for t in plug.lattice_tables)
    path = exact_optimum(env, env.start_stance, env.start_swing, 60000)
    assert_below_cost_to_go(env, path)


def plan_short(params, flat, tmp_path, plugin_set=None, mode="3d", **overrides):
    ps = params["default"].copy()
    if plugin_set:
        ps.set("plugin_set", plugin_set)
    for k, v in overrides.items():
        ps.set(k, v)
    planner = Planner(cache_dir=tmp_path)
    planner.load(ps)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(0.6, 0.0, 0.0), start=start, max_planning_time=8.0, mode=mode)
    res = planner.plan(req, flat)
    assert res.ok, res.message
    return res


def test_proven_optimal_only_with_an_admissible_heuristic(params, flat, tmp_path):
    res = plan_short(params, flat, tmp_path)
    assert res.stats["search_status"] == "optimal" and res.plan.final_epsilon == 1.0
    assert res.stats["optimal_in_search"] is True
    # the euclidean cost and the swing clearance read where the swing foot starts, which a one-foot state
    # forgets: epsilon 1 is a bound over the search's states, not a proof
    assert res.stats["proven_optimal"] is False
    # without them (2D, no map: no clearance; step costs that do not depend on the foot before) it is one
    markov = plan_short(params, flat, tmp_path, mode="2d", **{"euclidean_step_cost_estimator/weight": 0.0,
                                                             "euclidean_step_cost_estimator/rotation_weight": 0.0})
    assert markov.stats["search_status"] == "optimal" and markov.stats["proven_optimal"] is True
    # a shaping term inside the epsilon = 1 heuristic (inflated) proves nothing, even when the search ends at 1
    inflated = plan_short(params, flat, tmp_path, **{"informed_heuristic/scale": 1.5})
    assert inflated.stats["search_status"] == "optimal"
    assert inflated.stats["proven_optimal"] is False and inflated.stats["optimal_in_search"] is False
    assert inflated.plan.cost >= res.plan.cost - 1e-9
    # the original's heuristics (euclidean + step cost, summed) are not admissible either
    classic = plan_short(params, flat, tmp_path, plugin_set="classic")
    assert classic.stats["proven_optimal"] is False and classic.stats["optimal_in_search"] is False


def test_compiled_heuristics_match_their_numpy_reference(params, tmp_path):
    from common.sim.worlds import step
    from services.planner.core.state import FootPose
    terrain = rasterize(World([ground(), step(1.0, 1.6, 0.6, (-0.4, 0.4))]), 0.02, (-1.5, 3.0), (-1.5, 1.5))
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    goal = Feet.from_pose(Pose.from_xyz_rpy(2.2, 0.3, 0.0, 0.0, 0.0, 0.8), 0.22)
    env = planner.environment(start, goal, terrain, heuristics=True)
    plug = env.p.heuristics[0]
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-1.0, 2.8, 400), rng.uniform(-1.2, 1.2, 400)
    yaw = rng.uniform(-np.pi, np.pi, 400)
    for leg in (0, 1):
        stance = FootPose(1 - leg, 0.3, -0.2, 0.0, 0.0, 0.0, 0.5)
        fast = plug.estimate(env.ctx, leg, x, y, np.zeros(400), yaw, stance)
        ref = plug.estimate_reference(env.ctx, leg, x, y, np.zeros(400), yaw, stance)
        assert np.allclose(fast, ref, atol=1e-9)
        fast = plug.guide.estimate(env.ctx, leg, x, y, np.zeros(400), yaw, stance)
        ref = plug.guide.estimate_reference(env.ctx, leg, x, y, np.zeros(400), yaw, stance)
        assert np.allclose(fast, ref, atol=1e-9)


def walk_2m_env(params, tmp_path, world):
    """The default set's environment for a 2 m walk from the origin over ``world`` (rasterised)."""
    terrain = rasterize(world, 0.02, (-1.5, 3.0), (-1.5, 1.5))
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    return planner.environment(start, Feet.from_pose(Pose.from_xyz_rpy(2.0, 0.0, 0.0), 0.22), terrain)


def test_compiled_upper_body_check_matches_the_terrain_lookup(params, tmp_path):
    from common.model.geometry import wrap_angle
    from common.sim.worlds import box
    from services.planner.core.state import FootPose, StepBatch
    from services.planner.plugins.collision import rectangle_samples
    env = walk_2m_env(params, tmp_path, World([ground(), box((1.0, 0.6, 0.5), (0.4, 0.3, 1.0))]))
    body = next(c for c in env.p.collisions if c.name == "upper_body_collision_check")
    rng = np.random.default_rng(3)
    n = 500
    stance = FootPose(1, 0.8, 0.0, 0.0, 0.0, 0.0, 0.3)
    x, y, yaw = rng.uniform(0.3, 1.6, n), rng.uniform(-0.4, 0.6, n), rng.uniform(-0.5, 0.8, n)
    b = StepBatch.build(0, stance, stance, x, y, yaw, np.zeros(n), np.zeros(n), np.zeros(n))
    mid = stance.yaw + 0.5 * wrap_angle(yaw - stance.yaw)
    c, s = np.cos(mid), np.sin(mid)
    cx = 0.5 * (x + stance.x) + c * body.shift[0] - s * body.shift[1]
    cy = 0.5 * (y + stance.y) + s * body.shift[0] + c * body.shift[1]
    refs = []
    for fast, size in ((body.free(env.ctx, b), body.planning_size), (body.recheck_free(env.ctx, b), body.size)):
        px, py = rectangle_samples(cx, cy, mid, size, body.spacing)
        h = env.ctx.terrain.heights_at(np.column_stack([px.ravel(), py.ravel()])).reshape(px.shape)
        with np.errstate(invalid="ignore"):
            ref = ~(h > body.min_height).any(axis=1)
        assert (fast == ref).mean() > 0.99 and (~ref).sum() > 20
        refs.append(ref)
    assert (refs[1] & ~refs[0]).sum() > 5  # the planning margin refuses boxes the bare re-check lets through


def test_step_table_turns_by_whole_lattice_bins(params, tmp_path):
    """Turning in place by 180 degrees: each foot turns at most the three bins its two steps allow (default set,
    32 bins), so at least six moves per foot, twelve steps; the rounding slack of a table over its own yaw
    cells would let it turn a bin further per step and count fewer."""
    from services.planner.heuristic.step_table import StepSet, StepTable, TableSpec
    p = params["default"]
    poly = tuple(zip(p.get_floats("step_range/x"), p.get_floats("step_range/y")))
    lo, hi = p.get_floats("step_range/yaw")
    spec = TableSpec(StepSet(poly, 0.015, lo - 1e-6, hi + 1e-6), 0.05, 0.1, 0.03, 32, 2.7)
    tab = StepTable.load_or_compute(spec, tmp_path)
    assert list(tmp_path.glob("step_table-*.npy"))
    # a left foot beside its goal, facing back; the goal's right foot then needs as many
    same = tab.steps_to(np.array([0.0]), np.array([0.0]), np.array([math.pi]), True)[0]
    other_leg = tab.steps_to(np.array([0.0]), np.array([-0.22]), np.array([math.pi]), False)[0]
    assert same >= 12 and other_leg >= 11
    # off the lattice's yaws the table claims nothing beyond the distance and turn floor
    off = tab.steps_to(np.array([0.0]), np.array([0.0]), np.array([math.pi - 0.05]), True)[0]
    assert off < same


def test_lattice_table_moves_contain_every_step_the_planner_accepts(params, flat_map, tmp_path):
    """The lattice table's claim to no slack rests on this: every successor the planner accepts (generated, snapped,
    checked by the reachability raster) from a stance on the lattice is one of the table's integer moves."""
    from services.planner.core.state import FootPose, other
    from services.planner.heuristic.step_table import TableSpec, _lattice_offsets, _yaw_offsets
    planner = Planner(cache_dir=tmp_path)
    planner.load(params["default"])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    env = planner.environment(start, Feet.from_pose(Pose.from_xyz_rpy(1.0, 0.0, 0.0), 0.22), flat_map)
    lat = env.lat
    steps = env.ctx.cache["step_set"]
    spec = TableSpec(steps, 0.05, 0.1, lat.cell, lat.bins, 1.0, lattice=True)
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(12):
        leg, k = int(rng.integers(2)), int(rng.integers(lat.bins))
        stance = FootPose(leg, 0.5 + 0.02 * int(rng.integers(-5, 5)), 0.02 * int(rng.integers(-5, 5)), 0.0, 0.0, 0.0,
                          float(math.remainder(k * lat.bin_size, 2 * math.pi)))
        before = FootPose(other(leg), stance.x, stance.y + (0.22 if leg == 1 else -0.22), yaw=stance.yaw)
        batch = env.evaluate(env.candidates(stance, before, other(leg)), prefiltered=True)
        sign = 1.0 if other(leg) == 0 else -1.0  # a left swing lands on the stance's +y side
        allowed = {tuple(o) for o in _lattice_offsets(spec, k, sign, 0.0).tolist()}
        turns = set(_yaw_offsets(spec, sign))
        di = np.rint((batch.x - stance.x) / lat.cell).astype(int)
        dj = np.rint((batch.y - stance.y) / lat.cell).astype(int)
        dk = np.rint((batch.yaw - stance.yaw) / lat.bin_size).astype(int)
        dk = (dk + lat.bins // 2) % lat.bins - lat.bins // 2
        assert all((a, b) in allowed for a, b in zip(di.tolist(), dj.tolist()))
        assert set(dk.tolist()) <= turns
        checked += len(batch)
    assert checked > 1000
