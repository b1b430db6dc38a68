"""The planner end to end on the scenarios, with maps built from simulated scans."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize, step
from services.planner.planner import Planner
from tests.planner.conftest import SCENARIOS
from tests.planner.validity import check_plan, feet_sequence


def request(goal, start, **kw) -> StepPlanRequest:
    kw.setdefault("max_planning_time", 3.0)
    return StepPlanRequest(goal=goal, start=start, **kw)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_gives_a_valid_plan(name, planner, scanned_maps, start_feet):
    world, terrain = scanned_maps(name)
    gx, gy, gyaw = world.goal
    res = planner.plan(request(Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start_feet), terrain)
    assert res.ok, res.message
    plan = res.plan
    assert check_plan(plan, terrain) == []
    assert plan.terrain_version == terrain.version
    # the reported epsilon is the measured bound g(goal) / min f over OPEN with the admissible heuristic
    assert 1.0 <= plan.final_epsilon <= 1.1
    assert res.stats["optimal_in_search"] == (res.stats["search_status"] == "optimal")
    assert res.stats["proven_optimal"] is False  # the euclidean cost reads the swing foot's start
    assert all(0.0 <= s.risk <= 1.0 and 0.4 <= s.swing_duration <= 1.5 for s in plan.steps)
    assert all(s.step_duration == pytest.approx(s.swing_duration + 0.10) for s in plan.steps)  # atlas transfer
    assert plan.total_duration == pytest.approx(sum(s.step_duration for s in plan.steps))
    assert plan.cost == pytest.approx(sum(s.cost for s in plan.steps))
    original = {"flat": 10, "pitch_ramp": 10, "chevron_hurdle": 13, "mixed": 14}[name]
    assert len(plan.steps) <= original + 2
    st = res.stats
    assert st["expansions"] > 0 and st["successors_evaluated"] >= st["expansions"]
    assert st["time_to_first_solution"] is not None and st["planning_time"] >= st["time_to_first_solution"]
    assert "reachability_polygon" in st["plugin_time"]


def test_chevron_steps_over_blocks_with_a_higher_swing(planner, scanned_maps, start_feet):
    world, terrain = scanned_maps("chevron_hurdle")
    res = planner.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet), terrain)
    assert res.ok
    heights = [s.foot.pose.z for s in res.plan.steps]
    swings = [s.swing_height for s in res.plan.steps]
    assert max(heights) > 0.1 or max(swings) > 0.15  # it climbs onto or swings over the 0.15 m blocks


def test_ramp_steps_follow_the_slope(planner, scanned_maps, start_feet):
    world, terrain = scanned_maps("pitch_ramp")
    res = planner.plan(request(Pose.from_xyz_rpy(3.6, 0.0, 0.0), start_feet), terrain)
    on_slope = [s for s in res.plan.steps if 0.75 < s.foot.pose.x < 1.45]
    assert on_slope
    for s in on_slope:
        assert s.foot.pose.rpy[1] == pytest.approx(-math.radians(15), abs=0.05)


def plateau_world(height: float) -> World:
    return World([ground(), step(1.5, 3.5, height, (-2.0, 2.0))], "plateau", goal=(2.5, 0.0, 0.0))


def test_a_plateau_too_high_to_climb_has_no_solution_within_the_budget(planner, start_feet):
    world = plateau_world(0.5)
    terrain = rasterize(world, 0.02, (-1.0, 4.0), (-2.5, 2.5))
    res = planner.plan(request(Pose.from_xyz_rpy(2.5, 0.0, 0.5), start_feet, max_planning_time=2.0), terrain)
    assert res.status == ErrorCode.NO_SOLUTION
    assert "max_step_height" in res.message


def test_a_climbable_plateau_is_climbed(planner, start_feet):
    terrain = rasterize(plateau_world(0.15), 0.02, (-1.0, 4.0), (-2.5, 2.5))
    res = planner.plan(request(Pose.from_xyz_rpy(2.5, 0.0, 0.15), start_feet), terrain)
    assert res.ok, res.message
    assert res.plan.steps[-1].foot.pose.z == pytest.approx(0.15, abs=0.01)
    assert check_plan(res.plan, terrain) == []


def test_start_in_the_air_or_in_an_obstacle_is_invalid_start(planner, flat_map):
    high = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.5), 0.22)
    res = planner.plan(request(Pose.from_xyz_rpy(2.0, 0.0, 0.0), high), flat_map)
    assert res.status == ErrorCode.INVALID_START and "air" in res.message
    world = World([ground(), box((0.0, 0.0, 0.25), (0.6, 0.8, 0.5))])
    terrain = rasterize(world, 0.02, (-1.5, 3.5), (-2.0, 2.0))
    inside = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    res = planner.plan(request(Pose.from_xyz_rpy(2.0, 0.0, 0.0), inside), terrain)
    assert res.status == ErrorCode.INVALID_START and "obstacle" in res.message


def test_goal_in_the_air_or_on_an_obstacle_edge_is_invalid_goal(planner, flat_map, start_feet):
    res = planner.plan(request(Pose.from_xyz_rpy(9.0, 0.0, 0.0), start_feet), flat_map)
    assert res.status == ErrorCode.INVALID_GOAL
    floating = Feet.from_pose(Pose.from_xyz_rpy(2.0, 0.0, 0.6), 0.22)
    res = planner.plan(request(floating, start_feet), flat_map)
    assert res.status == ErrorCode.INVALID_GOAL and "air" in res.message
    world = World([ground(), box((2.0, 0.11, 0.2), (0.3, 0.3, 0.4))])
    terrain = rasterize(world, 0.02, (-1.5, 3.5), (-2.0, 2.0))
    res = planner.plan(request(Pose.from_xyz_rpy(2.0 + 0.15, 0.0, 0.0), start_feet), terrain)
    assert res.status == ErrorCode.INVALID_GOAL


def side_goal() -> Pose:
    return Pose.from_xyz_rpy(1.2, 1.0, 0.0, 0.0, 0.0, math.pi / 2)


def test_rtr_set_gives_rotate_translate_rotate_with_more_steps(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"])
    omni = p.plan(request(side_goal(), start_feet), flat_map)
    p.load(params["rtr"])
    rtr = p.plan(request(side_goal(), start_feet), flat_map)
    assert omni.ok and rtr.ok, (omni.message, rtr.message)
    assert len(rtr.plan.steps) > len(omni.plan.steps)
    assert check_plan(rtr.plan, flat_map) == []
    feet = feet_sequence(rtr.plan)[1:]
    for a, b in zip(feet, feet[1:]):
        c, s = math.cos(a.pose.yaw), math.sin(a.pose.yaw)
        dx = c * (b.pose.x - a.pose.x) + s * (b.pose.y - a.pose.y)
        dy = abs(-s * (b.pose.x - a.pose.x) + c * (b.pose.y - a.pose.y))
        turn = abs(math.remainder(b.pose.yaw - a.pose.yaw, 2 * math.pi)) > 1e-3
        assert not (turn and abs(dx) > 0.05 + 1e-9), "a turning step also moves forward"
        assert not (abs(dx) > 0.02 + 1e-9 and abs(dy - 0.22) > 0.02 + 1e-9), "a step moves forward and sideways"


def test_start_foot_auto_picks_the_goal_side_and_can_be_forced(planner, flat_map, start_feet):
    left = planner.plan(request(Pose.from_xyz_rpy(1.0, 0.6, 0.0), start_feet), flat_map)
    right = planner.plan(request(Pose.from_xyz_rpy(1.0, -0.6, 0.0), start_feet), flat_map)
    assert left.plan.steps[0].foot.leg == "left" and right.plan.steps[0].foot.leg == "right"
    forced = planner.plan(request(Pose.from_xyz_rpy(1.0, 0.6, 0.0), start_feet, start_foot="right"), flat_map)
    assert forced.ok and forced.plan.steps[0].foot.leg == "right"


def test_goal_given_as_feet_and_two_foot_goal(planner, flat_map, start_feet):
    goal = Feet.from_pose(Pose.from_xyz_rpy(2.0, 0.3, 0.0, 0, 0, 0.3), 0.22)
    res = planner.plan(request(goal, start_feet), flat_map)
    assert res.ok
    last = res.plan.steps[-1].foot
    assert np.allclose(last.pose.position[:2], goal[last.leg].pose.position[:2], atol=1e-9)
    assert check_plan(res.plan, flat_map) == []


def test_same_request_gives_the_same_plan(planner, scanned_maps, start_feet):
    _, terrain = scanned_maps("chevron_hurdle")
    req = request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_expansions=400)
    a, b = planner.plan(req, terrain), planner.plan(req, terrain)
    assert [s.foot.pose.position.tolist() for s in a.plan.steps] == [s.foot.pose.position.tolist() for s in b.plan.steps]
    assert a.stats["expansions"] == b.stats["expansions"]


def test_callbacks_report_progress_and_every_improved_plan(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"].merged({"informed_heuristic": {"scale": 0.9}, "search": {"feedback_rate": 50.0}}))
    progress, solutions = [], []
    res = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_planning_time=1.0), flat_map,
                 on_progress=progress.append, on_solution=lambda plan, info: solutions.append((plan, info)))
    assert res.ok and solutions
    costs = [info["cost"] for _, info in solutions]
    assert costs == sorted(costs, reverse=True)
    assert progress and {"expansions", "epsilon", "best_cost", "elapsed", "recent"} <= set(progress[-1])
    assert progress[-1]["recent"].shape[1] == 3 and len(progress[-1]["recent"]) <= 256


def test_cancel_token_stops_the_search(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"].merged({"informed_heuristic": {"scale": 0.5}}))
    cancel = threading.Event()
    cancel.set()
    res = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_planning_time=10.0), flat_map,
                 cancel=cancel)
    assert res.status == ErrorCode.CANCELLED
    assert res.stats["planning_time"] < 2.0


def test_budgets_on_time_expansions_and_steps(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"])
    few = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_steps=4), flat_map)
    assert few.status == ErrorCode.NO_SOLUTION and "4 steps" in few.message
    exp = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_expansions=3), flat_map)
    assert exp.status == ErrorCode.NO_SOLUTION and exp.stats["expansions"] <= 3
    p.load(params["default"].merged({"informed_heuristic": {"scale": 0.3}}))
    slow = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_planning_time=0.05), flat_map)
    assert slow.ok or slow.status == ErrorCode.TIMEOUT
    assert slow.stats["planning_time"] < 0.5


def test_bad_input_is_a_result_not_an_exception(planner, flat_map, start_feet):
    assert planner.plan(request(Pose.from_xyz_rpy(1, 0, 0), None), flat_map).status == ErrorCode.INVALID_START
    assert planner.plan(request(Pose.from_xyz_rpy(1, 0, 0), start_feet, mode="4d"), flat_map).status == \
        ErrorCode.INVALID_PARAMETERS
    nan_goal = Pose(np.array([np.nan, 0.0, 0.0]))
    assert planner.plan(request(nan_goal, start_feet), flat_map).status == ErrorCode.INVALID_GOAL
    assert Planner().plan(request(Pose.from_xyz_rpy(1, 0, 0), start_feet), flat_map).status == \
        ErrorCode.INVALID_PARAMETERS
    far = planner.plan(request(Pose.from_xyz_rpy(400.0, 0.0, 0.0), start_feet, mode="2d"), None)
    assert far.status == ErrorCode.INVALID_GOAL and "too far" in far.message


def test_2d_mode_plans_around_occupied_cells(params, start_feet):
    world = World([ground(), box((1.5, 0.0, 0.5), (0.4, 1.2, 1.0))])
    terrain = rasterize(world, 0.02, (-1.5, 4.5), (-2.5, 2.5))
    p = Planner()
    p.load(params["atlas_2d"])
    res = p.plan(request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, mode="2d"), terrain)
    assert res.ok, res.message
    assert all(s.foot.pose.z == 0.0 and s.support == 1.0 for s in res.plan.steps)
    for s in res.plan.steps:
        x, y = s.foot.pose.x, s.foot.pose.y
        assert not (1.3 - 0.13 < x < 1.7 + 0.13 and abs(y) < 0.6 + 0.07)
    assert any(abs(s.foot.pose.y) > 0.6 for s in res.plan.steps)


def test_occupancy_grid_in_the_request_is_respected(params, start_feet):
    p = Planner()
    p.load(params["atlas_2d"])
    occ = np.zeros((100, 250), bool)
    occ[:, 70:80] = True
    occ[45:55, 70:80] = False
    occ[:, :] |= False
    grid = {"resolution": 0.02, "origin": [-1.0, -1.0], "data": occ}
    res = p.plan(request(Pose.from_xyz_rpy(2.5, 0.0, 0.0), start_feet, mode="2d",
                         data={"occupancy_grid": grid}), None)
    assert res.status in (ErrorCode.NO_SOLUTION, ErrorCode.TIMEOUT) or all(
        not (0.4 - 0.13 <= s.foot.pose.x <= 0.6 + 0.13) or abs(s.foot.pose.y) < 0.1 for s in res.plan.steps)


def test_loading_a_new_set_between_plans_keeps_a_running_plan_on_its_plugins(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"])
    before = p._snapshot
    started, done = threading.Event(), []

    def slow(progress):
        started.set()

    t = threading.Thread(target=lambda: done.append(p.plan(
        request(Pose.from_xyz_rpy(3.0, 0.0, 0.0), start_feet, max_planning_time=0.5), flat_map, on_progress=slow)))
    t.start()
    report = p.load(params["rtr"])
    t.join()
    assert "rotate_translate_rotate" in report.created
    assert p._snapshot is not before and done and done[0].ok
    assert any(type(x).__name__ == "RotateTranslateRotate" for x in p._snapshot.reachability)
    assert not any(type(x).__name__ == "RotateTranslateRotate" for x in before.reachability)


def test_other_robots_plan(params, flat_map):
    for name, sep in (("thormang3", 0.217), ("small_humanoid", 0.10)):
        p = Planner()
        p.load(params[name])
        start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
        res = p.plan(request(Pose.from_xyz_rpy(1.0, 0.0, 0.0), start), flat_map)
        assert res.ok, (name, res.message)
        longest = max(abs(b.foot.pose.x - a.foot.pose.x) for a, b in zip(res.plan.steps, res.plan.steps[1:]))
        assert longest <= (0.13 if name == "thormang3" else 0.15) + 0.02 + 1e-9  # one lattice cell of rounding
    assert res.plan.data["robot"] == "small_humanoid"


def test_start_at_the_edge_of_the_map(planner):
    terrain = rasterize(World([ground()]), 0.02, (0.0, 4.0), (-1.0, 1.0))
    start = Feet.from_pose(Pose.from_xyz_rpy(0.05, 0.0, 0.0), 0.22)
    res = planner.plan(request(Pose.from_xyz_rpy(2.0, 0.0, 0.0), start), terrain)
    assert res.ok, res.message
    assert check_plan(res.plan, terrain) == []
