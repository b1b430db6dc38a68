"""The body path: round a wall, NO_PATH with its reason at once for a goal in a pen, over unknown ground to a goal
beyond the map, the compiled search equal to its reference, and plans through waypoints and along a body path."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy import ndimage

from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.solids import ramp
from common.sim.worlds import World, box, ground, make_world, rasterize
from services.planner import route
from services.planner.heuristic import body_path_kernel
from services.planner.heuristic.body_search import astar_reference, shortcut_reference
from services.planner.heuristic.traversability import (
    BodyLimits,
    _disc,
    block_stats_reference,
    disc_filter,
    traversability,
)


def ask(planner, terrain, goal, start=(0.0, 0.0), **kw) -> dict:
    req = {"start": Pose.from_xyz_rpy(*start, 0.0).to_dict(), "goal": Pose.from_xyz_rpy(*goal, 0.0).to_dict(), **kw}
    return route.body_path_reply(req, planner, terrain, None)


def xy(out: dict) -> np.ndarray:
    return np.array([p["position"][:2] for p in out["path"]])


def along(points: np.ndarray, step: float = 0.02) -> np.ndarray:
    """Points every ``step`` metres along a polyline."""
    out = [points[:1]]
    for a, b in zip(points, points[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


@pytest.fixture(scope="module")
def walled():
    """A 1 m high wall across the way from (0, 0) to (4, 0), 3 m long."""
    return rasterize(World([ground(), box((2.0, 0.0, 0.5), (0.1, 3.0, 1.0))]), 0.02, (-1.0, 5.0), (-3.0, 3.0))


def test_the_body_path_goes_round_a_wall(planner, walled):
    out = ask(planner, walled, (4.0, 0.0))
    assert out["status"] == "FOUND" and out["reason_code"] == "", out
    pts = along(xy(out))
    assert np.allclose(pts[0], [0.0, 0.0]) and np.allclose(pts[-1], [4.0, 0.0])
    crossing = pts[np.abs(pts[:, 0] - 2.0) < 0.05]
    assert len(crossing) and np.abs(crossing[:, 1]).min() > 1.5 + 0.2, "it passes the wall's end with clearance"
    z = walled.heights_at(pts)
    assert np.nanmax(z) < 0.05, "no point of the path is on the wall"
    assert 4.0 < out["length_m"] < 7.5 and out["known_fraction"] == 1.0
    assert [p["position"][2] for p in out["path"]] == pytest.approx([0.0] * len(out["path"]), abs=1e-6)


def test_another_parameter_set_uses_its_own_limits(planner, walled):
    small = ask(planner, walled, (4.0, 0.0), parameter_set="small_humanoid")
    atlas = ask(planner, walled, (4.0, 0.0))
    assert small["parameter_set"] == "small_humanoid" and small["status"] == "FOUND"
    assert small["expansions"] > 4 * atlas["expansions"], "its 4 cm cells are a finer grid than atlas's 10 cm"


def test_a_goal_in_a_closed_pen_is_no_path_enclosed_at_once(planner):
    pen = rasterize(make_world("pen_goal"), 0.02, (-4.0, 12.0), (-6.0, 6.0))
    ask(planner, pen, (3.0, 0.0))  # compiled and warm
    t0 = time.perf_counter()
    out = ask(planner, pen, (3.0, 0.0))
    took = time.perf_counter() - t0
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "ENCLOSED"), out
    assert "enclosed" in out["reason"] and "max_step_height" in out["reason"]
    end = xy(out)[-1]
    outside = max(abs(end[0] - 3.0), abs(end[1])) > 0.8  # the pen's walls: 0.7 to 0.8 m from its centre
    assert outside and np.hypot(end[0] - 3.0, end[1]) < 1.3, "the path ends at the reached point nearest the goal"
    assert took < 0.1, took


def test_a_goal_below_a_cliff_has_no_path_on_a_fixed_map_and_a_way_past_a_rolling_windows_open_edge(planner):
    """The plateau's cliff closes it on three sides; its fourth edge (x -4) is the map's. Nothing lies beyond a
    fixed map: the goal is cut off within it. Beyond a rolling window the ground is unknown, so a way may lead
    out past that edge (the robot would see the rest when it got there); with the whole plateau in the window the
    start is closed in."""
    cliff = rasterize(make_world("cliff_goal"), 0.02, (-4.0, 12.0), (-6.0, 6.0))
    out = ask(planner, cliff, (3.0, 0.0), start=(0.3, 0.0))
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "ENCLOSED"), out
    assert "x -4.0 to 12.0 m" in out["reason"] and "fixed map" in out["reason"] and xy(out)[-1][0] < 1.8
    assert out["elapsed_ms"] < 500
    rolling = cliff.copy()
    rolling.rolling = True
    out = ask(planner, rolling, (3.0, 0.0), start=(0.3, 0.0))
    assert out["status"] == "FOUND" and xy(out)[:, 0].min() < -4.0 and out["known_fraction"] < 0.9, out
    whole = rasterize(make_world("cliff_goal"), 0.02, (-6.0, 6.0), (-6.0, 6.0))
    whole.rolling = True
    out = ask(planner, whole, (3.0, 0.0), start=(0.3, 0.0))
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "START_BLOCKED"), out
    assert out["elapsed_ms"] < 500 and xy(out)[-1][0] < 1.8


def test_a_goal_beyond_a_rolling_map_is_reached_over_unknown_ground_and_beyond_a_fixed_one_refused(planner, flat_map):
    rolling = flat_map.copy()
    rolling.rolling = True
    out = ask(planner, rolling, (9.0, 0.0))
    assert out["status"] == "FOUND", out
    assert 0.3 < out["known_fraction"] < 0.7 and out["length_m"] == pytest.approx(9.0, abs=0.05)
    out = ask(planner, flat_map, (9.0, 0.0))
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "GOAL_BLOCKED"), out
    assert "off the fixed map" in out["reason"]


def test_a_dead_end_whose_way_out_leaves_the_rolling_window_has_a_body_path_past_its_edge(planner):
    """long_trail's dead end seen from its cap: the window's edge (x 20.5) cuts leg D's corridor, too narrow
    there for the body's clearance; the way back out runs past the edge, over ground the robot saw before."""
    from common.sim.long_trail import long_trail
    world = long_trail()
    trail = rasterize(world, 0.02, (20.5, 32.5), (0.0, 12.0))
    trail.rolling = True
    out = ask(planner, trail, world.goal[:2], start=(26.0, 5.6))
    assert out["status"] == "FOUND", out
    pts = along(xy(out))
    assert pts[:, 0].min() < 20.5 and pts[:, 1].max() > 7.0, "back up the dead end and out past the window's edge"
    assert out["elapsed_ms"] < 100
    fixed = trail.copy()
    fixed.rolling = False
    assert ask(planner, fixed, world.goal[:2], start=(26.0, 5.6))["reason_code"] == "ENCLOSED"


def test_a_goal_on_a_steep_slope_a_block_top_and_bad_input_are_refused(planner):
    steep = rasterize(World([ground(), ramp(2.0, 4.0, 2.0, 2.0)]), 0.02, (-1.0, 5.0), (-2.0, 2.0))  # 45 degrees
    out = ask(planner, steep, (3.0, 0.0))
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "GOAL_BLOCKED"), out
    assert "slopes over max_slope" in out["reason"]
    block = rasterize(World([ground(), box((3.0, 0.0, 0.5), (1.0, 1.0, 1.0))]), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    out = ask(planner, block, (3.0, 0.0))
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "ENCLOSED"), "the block's top is ground closed in"
    with pytest.raises(ServiceError, match="parameter set"):
        ask(planner, block, (2.0, 0.0), parameter_set="no_such_set")
    with pytest.raises(ServiceError, match="robot's feet"):
        route.body_path_reply({"goal": Pose.from_xyz_rpy(1, 0, 0).to_dict()}, planner, block, None)
    bad = {"goal": {"position": [1.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 0.0]}, "start": Pose().to_dict()}
    with pytest.raises(ServiceError, match="goal: quaternion"):
        route.body_path_reply(bad, planner, block, None)


def test_waypoints_route_the_body_path_through_them(planner, flat_map):
    wp = [Pose.from_xyz_rpy(1.0, 1.5, 0.0).to_dict(), Pose.from_xyz_rpy(3.0, -1.5, 0.0).to_dict()]
    out = ask(planner, flat_map, (4.0, 0.0), waypoints=wp)
    pts = along(xy(out))
    for w in ((1.0, 1.5), (3.0, -1.5)):
        assert np.hypot(pts[:, 0] - w[0], pts[:, 1] - w[1]).min() < 1e-9, w  # a vertex on each waypoint
    assert out["path"][-1]["orientation"] == pytest.approx(Pose.from_xyz_rpy(4.0, 0.0, 0.0).to_dict()["orientation"])


def _random_layer(seed: int, shape=(40, 50)) -> tuple[np.ndarray, np.ndarray]:
    """Costs (a quarter blocked) and levels (some unknown) of a random layer."""
    rng = np.random.default_rng(seed)
    cost = 1.0 + rng.random(shape) * 2.0
    cost[rng.random(shape) < 0.25] = np.inf
    level = np.round(rng.random(shape) * 0.5, 1)
    level[rng.random(shape) < 0.2] = np.nan
    return cost, level


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_search_and_shortcut_equal_their_references(seed):
    cost, level = _random_layer(seed)
    w = cost.shape[1]
    free = np.flatnonzero(np.isfinite(cost.ravel()))
    s, t = int(free[0]), int(free[-1])
    for goal, budget, dz in ((t, 10_000, 0.25), (-1, 10_000, 0.25), (t, 50, 0.25), (t, 10_000, 10.0)):
        got = body_path_kernel.astar(cost, level, dz, s, goal, 0.1, 1.0, budget)
        want = astar_reference(cost, level, dz, s, goal, 0.1, 1.0, budget)
        assert got[0] == want[0] and got[3:] == want[3:]
        assert np.array_equal(got[1], want[1]) and np.array_equal(got[2], want[2])
    dz = 0.25
    status, g, parent, best, _ = body_path_kernel.astar(cost, level, dz, s, t, 0.1, 1.0, 10_000)
    chain = [t if status == 1 else best]
    while parent[chain[-1]] >= 0:
        chain.append(int(parent[chain[-1]]))
    cells = np.array(chain[::-1], np.int64)
    rows, cols = cells // w, cells % w
    for lv, d in ((level, dz), (np.zeros_like(level), 1.0)):
        keep = body_path_kernel.shortcut(cost, lv, d, rows, cols, g[cells], 0.1, 80)
        assert np.array_equal(keep, shortcut_reference(cost, lv, d, rows, cols, g[cells], 0.1, 80))
        assert keep[0] == 0 and keep[-1] == len(cells) - 1


@pytest.mark.parametrize("first", [(0, 0), (-7, 13), (31, -4), (500, 0)])
def test_the_compiled_block_statistics_equal_their_reference(first):
    terrain = rasterize(make_world("mixed"), 0.02, (-1.0, 5.0), (-1.0, 1.0))
    terrain.height[::7, ::3] = np.nan  # unknown cells inside blocks
    terrain.normal[::5, ::11, 2] = np.nan
    args = (terrain.height, terrain.normal[:, :, 2], *first, 5, 25, 70, 0.05)
    got, want = body_path_kernel.block_stats(*args), block_stats_reference(*args)
    for a, b in zip(got[:3], want[:3]):
        assert np.array_equal(a, b)
    for a, b in zip(got[3:], want[3:]):
        assert np.allclose(a, b, equal_nan=True, rtol=0, atol=1e-9)
    assert (got[0] > 0).any() or first == (500, 0)


@pytest.mark.parametrize("radius", [1.0, 2.5 - 1e-9, 2.5, 5.5 - 1e-9, 6.25])
def test_the_disc_filter_by_rows_equals_the_footprint_filter(radius):
    rng = np.random.default_rng(int(radius * 10))
    v = rng.random((37, 53))
    v[rng.random(v.shape) < 0.3] = np.inf
    high = np.where(np.isinf(v), -np.inf, v)
    disc = _disc(radius)
    assert np.array_equal(disc_filter(high, radius, True),
                          ndimage.maximum_filter(high, footprint=disc, mode="constant", cval=-np.inf))
    assert np.array_equal(disc_filter(v, radius, False),
                          ndimage.minimum_filter(v, footprint=disc, mode="constant", cval=np.inf))


def test_stairs_are_climbed_by_the_robot_whose_steps_reach_them_only(planner, params):
    stairs = rasterize(make_world("stairs"), 0.02, (-1.0, 7.0), (-3.0, 3.0))
    goal = make_world("stairs").goal[:2]
    atlas = ask(planner, stairs, goal)
    assert atlas["status"] == "FOUND" and np.abs(along(xy(atlas))[:, 1]).max() < 0.3, "0.15 m risers: straight up"
    small = ask(planner, stairs, goal, parameter_set="small_humanoid")  # its steps rise 0.05 m at most
    assert (small["status"], small["reason_code"]) == ("NO_PATH", "ENCLOSED"), "the goal's floor is 0.15 m up"
    end = small["path"][-1]["position"]
    assert "0.05 m" in small["reason"] and abs(end[1]) > 1.5 and end[2] == pytest.approx(0.0), "beside the floor"
    assert atlas["path"][-1]["position"][2] == pytest.approx(0.15)


def test_stepping_stones_over_a_pit_are_crossed_and_the_pit_is_not(planner):
    """The stones' tops are the level the feet walk at; the pit between and beside them is 0.5 m down."""
    stones = rasterize(make_world("stepping_stones"), 0.02, (-1.0, 5.0), (-3.0, 3.0))
    out = ask(planner, stones, make_world("stepping_stones").goal[:2])
    assert out["status"] == "FOUND", out
    pts = along(xy(out))
    over = pts[(pts[:, 0] > 0.85) & (pts[:, 0] < 2.7)]
    assert len(over) and np.abs(over[:, 1]).max() < 0.3 and out["length_m"] < 4.0, "along the stones"
    assert (stones.heights_at(xy(out)) > -0.05).all(), "no vertex down in the pit"


@pytest.mark.parametrize("name", ["mixed", "stepping_stones", "l_corridor"])
def test_scanned_courses_have_a_body_path_to_their_goal(planner, scanned_maps, name):
    """On maps fused from simulated scans (noise, shadows, unscanned strips) every course a robot walks has one."""
    world, terrain = scanned_maps(name)
    out = ask(planner, terrain, world.goal[:2])
    assert out["status"] == "FOUND", out
    assert out["elapsed_ms"] < 100


def test_unknown_ground_beyond_the_map_costs_more_and_blocks_nothing(params, flat_map):
    lim = BodyLimits.from_params(params["default"])
    beyond = traversability(flat_map, (3.0, 8.0, -1.0, 1.0), lim)
    assert beyond.known[:, :5].all() and not beyond.known[:, -5:].any()
    assert np.isfinite(beyond.cost).all() and beyond.cost[:, -1].min() == pytest.approx(1.0 + lim.unknown_cost)


def test_a_plan_with_two_waypoints_passes_both(planner, flat_map, start_feet):
    waypoints = [Pose.from_xyz_rpy(1.0, 0.5, 0.0), Pose.from_xyz_rpy(2.0, -0.5, 0.0)]
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start_feet, waypoints=waypoints,
                                       max_planning_time=3.0, first_solution_only=True), flat_map)
    assert res.ok, res.message
    steps = res.plan.steps
    assert [s.index for s in steps] == list(range(len(steps)))
    assert all(a.foot.leg != b.foot.leg for a, b in zip(steps, steps[1:])), "the feet alternate across stretches"
    reached = res.plan.data["waypoint_steps"]
    assert len(reached) == 2 and reached[0] < reached[1] < len(steps) - 1
    for w, i in zip(waypoints, reached):
        mid = 0.5 * (steps[i].foot.pose.position[:2] + steps[i - 1].foot.pose.position[:2])
        assert np.hypot(*(mid - w.position[:2])) < 0.1, (w.position, mid)
    parts = res.stats["stretches"]
    assert len(parts) == 3 and res.stats["expansions"] == sum(p["expansions"] for p in parts)
    assert res.stats["planning_time"] >= res.stats["time_to_first_solution"] > parts[0]["planning_time"]


def test_a_plan_request_may_carry_a_body_path_for_its_guide(planner, walled, start_feet):
    out = ask(planner, walled, (4.0, 0.0))
    path = [Pose.from_dict(p) for p in out["path"]]
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(4.0, 0.0, 0.0), start=start_feet, body_path=path,
                          max_planning_time=5.0, first_solution_only=True)
    res = planner.plan(req, walled)
    assert res.ok, res.message
    ys = [s.foot.pose.y for s in res.plan.steps]
    assert max(np.abs(ys)) > 1.6, "the search region covers the body path, which leads round the wall's end"
    assert StepPlanRequest.from_dict(req.to_dict()).body_path[1].x == pytest.approx(path[1].x)
    far = path + [Pose.from_xyz_rpy(4.0, 30.0, 0.0), Pose.from_xyz_rpy(60.0, 30.0, 0.0)]  # it goes on, far away
    near = StepPlanRequest(goal=Pose.from_xyz_rpy(1.0, 0.0, 0.0), start=start_feet, body_path=far,
                           max_planning_time=5.0, first_solution_only=True)
    assert planner.plan(near, walled).ok, "a sub-goal on a long body path searches round its own part of it"
    assert route.path_between(far, Pose(), Pose.from_xyz_rpy(4.0, 0.0, 0.0)) == path


def test_the_start_may_be_given_as_feet(planner, walled):
    feet = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    out = route.body_path_reply({"start": feet.to_dict(), "goal": Pose.from_xyz_rpy(1.0, 0.0, 0.0).to_dict()},
                                planner, walled, None)
    assert out["status"] == "FOUND" and out["terrain_version"] == walled.version
    near = ask(planner, walled, (0.03, 0.02))  # the goal in the start's own cell
    assert near["status"] == "FOUND" and xy(near).tolist() == [[0.0, 0.0], [0.03, 0.02]]


def test_the_stances_along_a_scanned_body_path_pass_the_planners_goal_check(planner, scanned_maps):
    """Navigation walks to stances along the body path: each must be one the planner accepts, so the path keeps
    the upper body's half width from walls (what the upper-body check refuses), not only the feet's margin."""
    from common.walking.body_route import route_candidates
    from services.planner.placement.feet_poses import feet_from_pose
    from services.planner.verdicts.goal_check import check_goals
    world, terrain = scanned_maps("l_corridor")
    start = Pose.from_xyz_rpy(0.0, 0.0, 0.0)
    goal = Pose.from_xyz_rpy(*world.goal[:2], 0.0, yaw=world.goal[2])
    out = ask(planner, terrain, (goal.x, goal.y))
    assert out["status"] == "FOUND", out
    path = [Pose.from_dict(p) for p in out["path"]]
    cands = route_candidates(path, start, goal, 0.25, 0.5, 8.0)[1:]
    verdicts = check_goals(planner, terrain, feet_from_pose(start, 0.22), cands)
    refused = [(round(c.x, 2), round(c.y, 2), v.reason) for c, v in zip(cands, verdicts)
               if not v.ok and v.reason_code == "NO_FOOTHOLD"]
    assert len(cands) > 10 and not refused, refused


def test_the_first_stretch_is_searched_whatever_the_time_and_the_rest_only_within_it(planner, walled):
    """A loaded planner may build its layer slower than ``max_time``: the path to one goal is still searched (the
    layer is paid for, the search bounded by its cells); stretches after the first stop at ``max_time``."""
    out = ask(planner, walled, (4.0, 0.0), max_time=0.0)
    assert out["status"] == "FOUND", out
    out = ask(planner, walled, (4.0, 0.0), max_time=0.0, waypoints=[Pose.from_xyz_rpy(1.0, 1.0, 0.0).to_dict()])
    assert (out["status"], out["reason_code"]) == ("NO_PATH", "TIMEOUT") and "before stretch 2" in out["reason"]
