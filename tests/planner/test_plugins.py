"""Each default plugin on hand-made batches: what a plugin author or robot integrator relies on."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common.model.errors import ErrorCode
from common.model.geometry import wrap_angle
from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from common.pluginlib.plugins import PluginError
from common.sim.worlds import World, box, ground, rasterize, step
from common.terrain.terrain_map import ElevationMap
from services.planner.core.plugin_types import OccupancyGrid, PlanningContext, PlanningFailure, Robot
from services.planner.core.state import LEFT, RIGHT, FootPose, Lattice, StepBatch
from services.planner.plugins import (
    collision,
    heuristics,
    informed_heuristic,
    post_process,
    reachability,
    state_generators,
    step_costs,
    step_plan_msg,
    terrain_model,
)


def make_ctx(params, terrain=None, mode="3d", goal=(3.0, 0.0, 0.0), occupancy=None):
    ps = params["default"]
    start = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)
    goal_feet = Feet.from_pose(Pose.from_xyz_rpy(goal[0], goal[1], 0, 0, 0, goal[2]), 0.22)
    gp = tuple(FootPose(i, f.pose.x, f.pose.y, 0.0, 0.0, 0.0, f.pose.yaw) for i, f in
               enumerate((goal_feet.left, goal_feet.right)))
    lat = Lattice.covering(0.02, 32, (-1.0, 4.0), (-1.5, 1.5))
    return PlanningContext(params=ps, robot=Robot.from_params(ps), mode=mode, terrain=terrain, lattice=lat,
                           start=start, goal=goal_feet, goal_poses=gp, occupancy=occupancy or {})


def terrain_of(world: World) -> ElevationMap:
    """``world`` rasterized at 2 cm over make_ctx's lattice window (x -1..4 m, y -1.5..1.5 m)."""
    return rasterize(world, 0.02, (-1.0, 4.0), (-1.5, 1.5))


def batch_of(steps, leg=LEFT, stance=None, before=None, z=None, roll=None, pitch=None, support=None):
    """Candidate steps given as (dx, dy, dyaw) relative to a stance at the origin (swing on the +y side)."""
    stance = stance or FootPose(RIGHT if leg == LEFT else LEFT, 0.0, 0.0)
    before = before or FootPose(leg, -0.3, 0.22 if leg == LEFT else -0.22)
    a = np.array(steps, float)
    sign = 1.0 if leg == LEFT else -1.0
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    x = stance.x + c * a[:, 0] - s * sign * a[:, 1]
    y = stance.y + s * a[:, 0] + c * sign * a[:, 1]
    n = len(a)
    f = lambda v, d: np.full(n, d) if v is None else np.asarray(v, float)
    return StepBatch.build(leg, stance, before, x, y, stance.yaw + sign * a[:, 2], f(z, stance.z), f(roll, 0.0),
                           f(pitch, 0.0), support=f(support, 1.0))


def configured(cls, params, name=None, local=None, override=None):
    p = cls(name or cls.lookup_name, local or {})
    ps = params["default"] if override is None else params["default"].merged(override)
    p.configure(ps)
    return p


# ---------------------------------------------------------------------------- state generator / reachability

def test_state_generator_covers_the_polygon_with_long_forward_steps(params):
    ctx = make_ctx(params)
    gen = configured(state_generators.ReachabilityStateGenerator, params)
    gen.prepare(ctx)
    stance = FootPose(RIGHT, 1.0, 2.0, yaw=0.5)
    x, y, yaw = gen.generate(ctx, stance, FootPose(LEFT, 0.8, 2.0), LEFT)
    lx = math.cos(0.5) * (x - 1.0) + math.sin(0.5) * (y - 2.0)
    ly = -math.sin(0.5) * (x - 1.0) + math.cos(0.5) * (y - 2.0)
    assert lx.max() == pytest.approx(0.38) and lx.min() == pytest.approx(-0.20)
    assert ly.min() == pytest.approx(0.20) and ly.max() == pytest.approx(0.35)
    assert set(np.round(yaw - 0.5, 3)) == {-0.196, 0.0, 0.196, 0.393}
    _, y_r, yaw_r = gen.generate(ctx, FootPose(LEFT, 0.0, 0.0), FootPose(RIGHT, 0.0, 0.0), RIGHT)
    assert y_r.max() == pytest.approx(-0.20) and set(np.round(yaw_r, 3)) == {0.196, 0.0, -0.196, -0.393}
    assert 100 < len(x) < 300


def test_reachability_polygon_limits(params):
    r = configured(reachability.ReachabilityPolygon, params)
    b = batch_of([(0.38, 0.20, 0.0), (0.30, 0.30, 0.0), (0.0, 0.22, 0.0), (-0.25, 0.22, 0.0), (0.1, 0.10, 0.0),
                  (0.1, 0.22, 0.45), (0.1, 0.22, -0.5)])
    assert r.reachable(None, b).tolist() == [True, False, True, False, False, False, False]
    up = batch_of([(0.2, 0.22, 0.0)] * 3, z=[0.19, 0.21, -0.25])
    assert r.reachable(None, up).tolist() == [True, False, False]
    tilted = batch_of([(0.2, 0.22, 0.0)] * 3, roll=[0.1, 0.4, 0.0], pitch=[0.0, 0.0, -0.4])
    assert r.reachable(None, tilted).tolist() == [True, False, False]
    mirrored = batch_of([(0.38, 0.20, 0.0), (0.0, 0.22, 0.3)], leg=RIGHT)
    assert mirrored.y[0] < 0 and r.reachable(None, mirrored).tolist() == [True, True]


def test_rotate_translate_rotate_policy(params):
    r = configured(reachability.RotateTranslateRotate, params)
    b = batch_of([(0.3, 0.22, 0.0), (0.0, 0.32, 0.0), (0.3, 0.32, 0.0), (0.0, 0.22, 0.39), (0.2, 0.22, 0.2)])
    assert r.reachable(None, b).tolist() == [True, True, False, True, False]


# ---------------------------------------------------------------------------- costs

def test_const_and_euclidean_costs(params):
    b = batch_of([(0.3, 0.22, 0.0), (0.0, 0.22, 0.0)], before=FootPose(LEFT, -0.3, 0.22))
    assert configured(step_costs.ConstStepCost, params).estimate(None, b).cost.tolist() == [0.1, 0.1]
    e = configured(step_costs.EuclideanStepCost, params).estimate(None, b).cost
    assert e == pytest.approx([0.5 * 0.6 + 0.0, 0.5 * 0.3])
    turned = batch_of([(0.3, 0.22, 0.39)], before=FootPose(LEFT, -0.3, 0.22))
    assert configured(step_costs.EuclideanStepCost, params).estimate(None, turned).cost[0] > e[0]


def test_ground_contact_cost_scales_and_rejects(params):
    g = configured(step_costs.GroundContactStepCost, params)
    b = batch_of([(0.2, 0.22, 0.0)] * 3, support=[1.0, 0.9, 0.8])
    sc = g.estimate(None, b)
    assert np.asarray(sc.cost_mult) == pytest.approx([1.0, 1 / 0.9, 1 / 0.8])
    assert np.asarray(sc.valid).tolist() == [True, True, False]
    b.unknown[:] = [0.0, 0.2, 0.0]
    assert np.asarray(g.estimate(None, b).risk)[1] == pytest.approx(0.2)


def test_boundary_cost(params):
    bnd = configured(step_costs.BoundaryStepCost, params)
    b = batch_of([(0.2, 0.22, 0.0), (0.36, 0.22, 0.0), (0.2, 0.22, 0.0), (0.1, 0.21, 0.3)],
                 z=[0.0, 0.0, 0.25, 0.0], before=FootPose(LEFT, -0.3, 0.22))
    sc = bnd.estimate(None, b)
    assert np.asarray(sc.valid).tolist() == [True, True, False, False]
    assert sc.risk[0] == 0.0 and sc.risk[1] == pytest.approx(0.06)
    assert sc.cost[1] == pytest.approx(0.06 ** 2)


def test_travel_time_cost_grows_with_distance_and_needs_positive_parabolas(params):
    t = configured(step_costs.TravelTimeStepCost, params)
    b = batch_of([(0.1, 0.22, 0.0), (0.38, 0.20, 0.0)], before=FootPose(LEFT, -0.3, 0.22))
    c = t.estimate(None, b).cost
    assert 0 < c[0] < c[1]
    with pytest.raises(PluginError):
        configured(step_costs.TravelTimeStepCost, params, local={"swing": {"parabol_a": 0.0}})


# ---------------------------------------------------------------------------- heuristics

def test_euclidean_and_step_cost_heuristics(params):
    ctx = make_ctx(params)
    x, y, z, yaw = np.array([0.0, 3.0]), np.array([0.11, 0.11]), np.zeros(2), np.zeros(2)
    e = configured(heuristics.EuclideanHeuristic, params).estimate(ctx, LEFT, x, y, z, yaw)
    assert e == pytest.approx([3.0, 0.0])
    sc = configured(heuristics.StepCostHeuristic, params).estimate(ctx, LEFT, x, y, z, yaw)
    assert sc == pytest.approx([0.1 * 3.0 / 0.38, 0.0])
    side = configured(heuristics.StepCostHeuristic, params).estimate(ctx, LEFT, np.array([3.0]), np.array([0.5]),
                                                                       np.zeros(1), np.zeros(1))
    assert side[0] == pytest.approx(0.1 * 0.39 / 0.065)


def test_informed_heuristic_bounds_travel_and_detects_a_disconnected_goal(params):
    x, y = np.array([0.5]), np.array([0.11])
    flat_ctx = make_ctx(params, terrain_of(World([ground()])))
    h_flat = configured(informed_heuristic.InformedHeuristic, params)
    h_flat.prepare(flat_ctx)
    straight = h_flat.estimate(flat_ctx, LEFT, x, y, np.zeros(1), np.zeros(1), FootPose(RIGHT, 0.5, -0.11))
    # admissible in the open: both feet still travel 2.5 m less the goal tolerance at 0.5 per metre, plus steps
    travel = 0.5 * 2 * (2.5 - 0.05)
    assert travel + 0.1 * 6 <= straight[0] <= travel + 0.1 * 14
    assert h_flat.admissible(flat_ctx) is False  # no planner: the step set and cost bound were not declared
    cliff = World([ground(), step(2.0, 4.5, 0.6, (-3.0, 3.0))])
    cctx = make_ctx(params, terrain_of(cliff))
    with pytest.raises(PlanningFailure) as err:
        configured(informed_heuristic.InformedHeuristic, params).prepare(cctx)
    assert err.value.code == ErrorCode.NO_SOLUTION


# ---------------------------------------------------------------------------- collision

def occupancy_with_block():
    occ = np.zeros((150, 250), bool)
    occ[70:80, 100:110] = True  # x 1.0..1.2, y -0.1..0.1
    return OccupancyGrid(0.02, (-1.0, -1.5), occ)


def test_foot_and_cell_collision_checks(params):
    ctx = make_ctx(params, occupancy={"foot": occupancy_with_block()})
    stance = FootPose(RIGHT, 0.9, -0.11)
    b = batch_of([(0.0, 0.11, 0.0), (0.2, 0.11, 0.0), (0.38, 0.3, 0.0)], stance=stance)
    foot = configured(collision.FootCollisionCheck, params)
    assert foot.free(ctx, b).tolist() == [False, False, True]
    cell = configured(collision.OccupancyGridCollisionCheck, params)
    assert cell.free(ctx, b).tolist() == [True, False, True]
    assert configured(collision.FootCollisionCheck, params).free(make_ctx(params), b).all()


def test_upper_body_check_against_terrain_and_grid(params):
    pillar = World([ground(), box((1.0, 0.7, 0.75), (0.2, 0.2, 1.5))])
    ctx = make_ctx(params, terrain_of(pillar))
    ub = configured(collision.UpperBodyCollisionCheck, params)
    ub.prepare(ctx)
    near = batch_of([(0.0, 0.22, 0.0)], stance=FootPose(RIGHT, 1.0, 0.0))
    far = batch_of([(0.0, 0.22, 0.0)], stance=FootPose(RIGHT, 1.0, -0.6))
    assert not ub.free(ctx, near)[0] and ub.free(ctx, far)[0]
    occ = np.zeros((150, 250), bool)
    occ[100:110, 95:105] = True
    gctx = make_ctx(params, occupancy={"body": OccupancyGrid(0.02, (-1.0, -1.5), occ)})
    ub.prepare(gctx)
    assert not ub.free(gctx, near)[0] and ub.free(gctx, far)[0]


# ---------------------------------------------------------------------------- post process, msg, terrain model

def test_swing_height_clears_the_block_between_footholds(params):
    hurdle = World([ground(), box((1.0, 0.0, 0.1), (0.1, 2.0, 0.2))])
    ctx = make_ctx(params, terrain_of(hurdle))
    pp = configured(post_process.StepDynamicsPostProcess, params)
    pp.prepare(ctx)
    stance = FootPose(RIGHT, 1.0, -0.11)
    b = batch_of([(0.3, 0.11, 0.0), (-0.2, 0.11, 0.0)], stance=stance, before=FootPose(LEFT, 0.7, 0.11))
    ok = pp.process_batch(ctx, b)
    assert ok.all()
    assert b.swing_height[0] >= 0.2 + pp.margin - 1e-6
    assert b.swing_height[1] >= pp.swing  # during the search a bound; the finished plan's is exact
    assert (b.step_duration == 0.63).all()
    start = Feet(Foot("left", Pose.from_xyz_rpy(0.7, 0.11, 0.0)), Foot("right", Pose.from_xyz_rpy(1.0, -0.11, 0.0)))
    over, short = (pp.process_plan(ctx, StepPlan(start=start, steps=[Step(0, Foot("left", Pose.from_xyz_rpy(x, 0.0, 0.0)))]))
                   for x in (1.3, 0.65))
    assert over.steps[0].swing_height >= 0.2 + pp.margin - 1e-6
    assert short.steps[0].swing_height == pytest.approx(pp.swing)
    tall = World([ground(), box((1.0, 0.0, 0.3), (0.1, 2.0, 0.6))])
    tctx = make_ctx(params, terrain_of(tall))
    pp.prepare(tctx)
    b2 = batch_of([(0.3, 0.11, 0.0)], stance=stance, before=FootPose(LEFT, 0.7, 0.11))
    assert not pp.process_batch(tctx, b2)[0]


def test_step_plan_msg_plugins_fill_robot_data(params):
    ctx = make_ctx(params)
    right_half = [[0.13, -0.07], [0.13, 0.0], [-0.13, 0.0], [-0.13, -0.07]]  # supported: the sole's right half
    st = Step(0, Foot("left", Pose.from_xyz_rpy(1.0, 0.1, 0.05, yaw=np.pi / 2)), swing_height=0.12,
              step_duration=0.63, support_polygon=right_half)
    plan = StepPlan(steps=[st])
    d = configured(step_plan_msg.DefaultStepPlanMsg, params)
    d.fill_step(ctx, st, FootPose(LEFT, 0.6, 0.1), FootPose(RIGHT, 0.8, -0.1))
    d.fill_plan(ctx, plan)
    assert st.data["lift_height"] == pytest.approx(0.17)
    hull = np.array(st.data["contact_hull"])  # the half polygon in the world: facing +y, its right half is at x >= 1
    assert hull.shape == (4, 3) and hull[:, 2] == pytest.approx(0.05)
    assert hull[:, 0].min() == pytest.approx(1.0) and hull[:, 0].max() == pytest.approx(1.07)
    assert hull[:, 1].min() == pytest.approx(-0.03) and hull[:, 1].max() == pytest.approx(0.23)
    assert plan.data["robot"] == "atlas"
    t = configured(step_plan_msg.Thormang3StepPlanMsg, params)
    t.fill_step(ctx, st, FootPose(LEFT, 0.6, 0.1), FootPose(RIGHT, 0.8, -0.1))
    t.fill_plan(ctx, plan)
    assert st.data["foot_z_swap"] == 0.12 and st.data["abs_step_time"] == pytest.approx(3.2 + 0.63)


def test_terrain_model_places_feet_and_counts_unknown_as_no_support(params):
    """Support is the share of the whole sole in contact: a sole half over unscanned ground is half supported
    (past a drop edge the sensor sees nothing), and its unknown share is reported apart as a risk too."""
    world = World([ground(), step(1.0, 3.0, 0.1, (-2.0, 2.0))])
    terrain = terrain_of(world)
    terrain.height[:, :60] = np.nan  # x < 0.2 unknown
    ctx = make_ctx(params, terrain)
    tm = configured(terrain_model.ElevationTerrainModel, params)
    pl = tm.place(ctx, np.array([2.0, 1.0, 0.2, -2.0]), np.zeros(4), np.zeros(4))
    assert pl.z[0] == pytest.approx(0.1) and pl.support[0] == 1.0
    assert 0.3 < pl.support[1] < 0.7 or pl.intrusion[1] > 0.01
    assert 0.3 < pl.unknown[2] < 0.7 and pl.support[2] == pytest.approx(1.0 - pl.unknown[2])
    assert not pl.valid[3]
    flat = tm.place(make_ctx(params, None, mode="2d"), np.zeros(2), np.zeros(2), np.zeros(2))
    assert flat.valid.all() and (flat.support == 1.0).all()


def test_soles_over_an_edge_are_resampled_finely(params):
    world = World([ground(), step(1.0, 3.0, 0.1, (-2.0, 2.0))])
    ctx = make_ctx(params, terrain_of(world))
    coarse = configured(terrain_model.ElevationTerrainModel, params,
                        override={"foot_contact_support": {"refine_samples": []}})
    fine = configured(terrain_model.ElevationTerrainModel, params)
    x = np.array([1.10])
    a = coarse.place(ctx, x, np.zeros(1), np.zeros(1))
    b = fine.place(ctx, x, np.zeros(1), np.zeros(1))
    assert a.support[0] == pytest.approx(5 / 6)
    assert b.support[0] == pytest.approx(0.23 / 0.26, abs=0.02) and b.support[0] > a.support[0]


def test_soles_settle_on_small_bumps_but_not_on_obstacles(params):
    ctx_for = lambda h: make_ctx(params, terrain_of(World([ground(), box((1.1, 0.0, h / 2), (0.04, 0.04, h))])))
    tm = configured(terrain_model.ElevationTerrainModel, params)
    rigid = configured(terrain_model.ElevationTerrainModel, params,
                       override={"foot_contact_support": {"max_settle": 0.0}})
    pebble = ctx_for(0.015)
    x, y, yaw = np.array([1.0]), np.array([0.0]), np.zeros(1)
    assert rigid.place(pebble, x, y, yaw).intrusion[0] > 0.01
    settled = tm.place(pebble, x, y, yaw)
    assert settled.intrusion[0] <= 0.01 and settled.z[0] == pytest.approx(0.005) and settled.support[0] == 1.0
    block = tm.place(ctx_for(0.06), x, y, yaw)
    assert block.intrusion[0] > 0.01


def test_third_party_plugin_from_a_plugin_set_needs_no_planner_change(params, tmp_path, monkeypatch):
    import yaml

    from common.model.messages import StepPlanRequest
    from services.planner.planner import Planner
    sets = yaml.safe_load(open("config/plugin_sets/planner.yaml"))
    sets["plugin_sets"]["no_right_turns"] = dict(sets["plugin_sets"]["default"])
    sets["plugin_sets"]["no_right_turns"]["forward_only"] = {"import": "tests.planner.thirdparty:ForwardOnly"}
    (tmp_path / "plugin_sets").mkdir()
    (tmp_path / "plugin_sets" / "planner.yaml").write_text(yaml.safe_dump(sets))
    monkeypatch.setenv("FOOTSTEP_CONFIG", str(tmp_path))
    p = Planner()
    p.load(params["default"].merged({"plugin_set": "no_right_turns"}))
    start = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)
    flat = terrain_of(World([ground()]))
    res = p.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=start), flat)
    assert res.ok
    from tests.planner.validity import feet_sequence
    seq = feet_sequence(res.plan)[1:]
    assert all(b.pose.relative_to(a.pose).x >= -1e-9 for a, b in zip(seq, seq[1:]))
    assert "forward_only" in res.stats["plugin_time"]


def test_upper_body_bounds_over_the_lattice_window_answer_as_the_whole_map_does(params):
    """The body check keeps bounds only over the map its request's lattice can reach; every box centred on that
    lattice gets the whole map's answer, and a step off it (a plan check's) falls back to the whole map."""
    posts = World([ground(), box((1.0, 0.45, 0.75), (0.2, 0.2, 1.5)), box((2.4, -0.9, 0.75), (0.2, 0.2, 1.5)),
                   box((3.6, 1.2, 0.75), (0.2, 0.2, 1.5))])
    terrain = rasterize(posts, 0.02, (-1.0, 6.0), (-2.0, 2.0))
    ctx = make_ctx(params, terrain)
    ctx.lattice = Lattice.covering(0.02, 32, (0.0, 3.0), (-1.0, 1.0))
    ub = configured(collision.UpperBodyCollisionCheck, params)
    ub.prepare(ctx)
    assert ub._hpad.shape[1] < terrain.height.shape[1] + 2  # a window, not the whole map
    rng = np.random.default_rng(3)
    for _ in range(20):
        st = FootPose(RIGHT, float(rng.uniform(0.2, 2.8)), float(rng.uniform(-0.8, 0.8)), yaw=float(rng.uniform(-3, 3)))
        b = batch_of(rng.uniform([-0.2, 0.15, -0.3], [0.35, 0.35, 0.4], (40, 3)), stance=st)
        inside = (b.x >= 0.0) & (b.x <= 3.0) & (b.y >= -1.0) & (b.y <= 1.0)
        b = b.subset(inside)
        yaw = st.yaw + 0.5 * wrap_angle(b.yaw - st.yaw)
        c, s = np.cos(yaw), np.sin(yaw)
        cx = 0.5 * (b.x + st.x) + c * ub.shift[0] - s * ub.shift[1]
        cy = 0.5 * (b.y + st.y) + s * ub.shift[0] + c * ub.shift[1]
        want = collision.boxes_clear_reference(terrain, cx, cy, yaw, *ub.box_bounds(bare=False)[:2], 0.5 * (b.z + st.z) + ub.min_height)
        assert np.array_equal(ub.free(ctx, b), want)
    assert not ub._whole
    off = batch_of([(0.0, 0.22, 0.0)], stance=FootPose(RIGHT, 3.6, 1.0))  # beside the third post, off the lattice
    assert not ub.free(ctx, off)[0] and ub._whole
