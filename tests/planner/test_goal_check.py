"""planner/check_goal's verdicts are the plan request's own: a goal it accepts is never refused as INVALID_GOAL,
and one it refuses is refused by the plan too, with the same reason (on a course half mapped, with obstacles)."""
from __future__ import annotations

import time

import numpy as np

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, make_world, rasterize
from services.planner.verdicts.goal_check import check_goals


def test_goal_check_agrees_with_the_plan_request(planner):
    world = make_world("mixed")
    terrain = rasterize(world, 0.02, (-1.0, 6.0), (-1.5, 1.5))
    rows, cols = (a.ravel() for a in np.mgrid[0:terrain.shape[0], 0:terrain.shape[1]])
    cx, _ = terrain.cell_centers(rows, cols)
    hide = cx > 4.6  # the far end is not mapped yet
    terrain.height[rows[hide], cols[hide]] = np.nan
    start = Feet.from_pose(Pose.from_xyz_rpy(3.0, 0.0, 0.0), 0.22)
    goals = [Pose.from_xyz_rpy(x, y, 0.0) for x in np.arange(3.5, 5.3, 0.1) for y in (0.0, 0.35)]
    verdicts = check_goals(planner, terrain, start, goals)
    assert any(v.ok for v in verdicts) and not all(v.ok for v in verdicts)
    for goal, v in zip(goals, verdicts):
        res = planner.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=0.3, first_solution_only=True),
                           terrain)
        refused = res.status == ErrorCode.INVALID_GOAL
        assert v.ok != refused, (goal.x, goal.y, v, res.message)
        if refused:
            assert res.message == v.reason


def test_connected_refuses_a_stretch_cut_off_by_unscanned_ground(planner):
    """The stairs as scanned from below: the landing's far half and the steps down are unseen, the floor beyond
    is seen. Those far goals pass the goal checks, but the plan finds them cut off; ``connected`` says so."""
    terrain = rasterize(make_world("stairs"), 0.02, (-1.0, 5.0), (-1.5, 1.5))
    rows, cols = (a.ravel() for a in np.mgrid[0:terrain.shape[0], 0:terrain.shape[1]])
    cx, _ = terrain.cell_centers(rows, cols)
    gap = (cx > 1.9) & (cx < 2.9)
    terrain.height[rows[gap], cols[gap]] = np.nan
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.22)
    goals = [Pose.from_xyz_rpy(x, 0.0, 0.0) for x in (3.4, 3.3, 2.4, 1.7, 1.6)]  # 2.4: in the gap
    plain = check_goals(planner, terrain, start, goals)
    assert [v.ok for v in plain] == [True, True, False, True, True], plain
    far = planner.plan(StepPlanRequest(goal=goals[0], start=start, max_planning_time=1.0), terrain)
    assert far.status == ErrorCode.NO_SOLUTION, far.message
    checked = check_goals(planner, terrain, start, goals, connected=True)
    assert [v.ok for v in checked] == [False, False, False, True, True], checked
    assert checked[0].code == "NO_SOLUTION" and "not connected" in checked[0].reason


def test_scan_stripes_no_foot_fits_on_do_not_connect(planner):
    """Seen from the landing, the steps down are scan stripes a few cells wide with gaps between: their heights
    are known, yet no sole fits at any heading. A goal beyond them is cut off now (at once, not after the whole
    budget), and connects once the treads are filled in."""
    terrain = rasterize(make_world("stairs"), 0.02, (-1.0, 5.0), (-1.5, 1.5))
    full = terrain.height.copy()
    rows, cols = (a.ravel() for a in np.mgrid[0:terrain.shape[0], 0:terrain.shape[1]])
    cx, _ = terrain.cell_centers(rows, cols)
    stripe = (np.floor((cx - 2.1) / 0.02).astype(int) % 12) < 3  # 6 cm seen of every 24 cm
    gap = (cx > 2.1) & (cx < 2.9) & ~stripe
    terrain.height[rows[gap], cols[gap]] = np.nan
    start = Feet.from_pose(Pose.from_xyz_rpy(1.9, 0.0, 0.6), 0.22)
    goals = [Pose.from_xyz_rpy(x, 0.0, 0.0) for x in (3.4, 3.2, 2.5, 2.0)]  # 2.5: between stripes
    checked = check_goals(planner, terrain, start, goals, connected=True)
    assert [v.ok for v in checked] == [False, False, False, True], checked
    res = planner.plan(StepPlanRequest(goal=goals[0], start=start, max_planning_time=2.0), terrain)
    assert res.status == ErrorCode.NO_SOLUTION, res.message
    assert "not mapped enough to stand on" in res.message and not res.stats.get("expansions")
    terrain.height[:] = full
    terrain.mark_changed((0, terrain.shape[0]), (0, terrain.shape[1]))
    assert check_goals(planner, terrain, start, goals[:1], connected=True)[0].ok
    res = planner.plan(StepPlanRequest(goal=goals[0], start=start, max_planning_time=2.0, first_solution_only=True),
                       terrain)
    assert res.ok, res.message


def _timed_check(planner, terrain, start, goals, diagnose=True):
    """The verdicts (``diagnose``, as a walk deciding whether to give up asks), against twice the planning budget
    (the reason must come by then)."""
    t = time.perf_counter()
    out = check_goals(planner, terrain, start, goals, connected=True, diagnose=diagnose)
    took = time.perf_counter() - t
    assert took <= 2 * planner.params.get_float("search/max_planning_time", 2.0), took
    return out


def test_an_unreachable_goal_gets_its_reason_word_at_once(planner):
    """Enclosed (inside a closed pen), off the map, no foothold (a box on the goal), no path (beyond a cliff):
    each refused with its reason word and whether scans could change it, well within twice the budget."""
    start = Feet.from_pose(Pose.from_xyz_rpy(1.2, 0.0, 0.0), 0.22)
    pen = rasterize(make_world("pen_goal"), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    v = _timed_check(planner, pen, start, [Pose.from_xyz_rpy(3.0, 0.0, 0.0), Pose.from_xyz_rpy(9.0, 0.0, 0.0),
                                           Pose.from_xyz_rpy(1.8, 0.0, 0.0)])
    plain = check_goals(planner, pen, start, [Pose.from_xyz_rpy(3.0, 0.0, 0.0)], connected=True)[0]
    assert (plain.reason_code, plain.final) == ("NO_PATH", False)  # without diagnose: cheap, not final
    assert (v[0].ok, v[0].code, v[0].reason_code, v[0].final) == (False, "NO_SOLUTION", "ENCLOSED", True), v[0]
    assert "enclosed" in v[0].reason and "max_step_height" in v[0].reason
    assert (v[1].reason_code, v[1].final) == ("OFF_MAP", True) and v[2].ok and v[2].reason_code == ""
    rolling = pen.copy()
    rolling.rolling = True  # a map that follows the robot: the goal's ground comes into it as the robot walks
    off = check_goals(planner, rolling, start, [Pose.from_xyz_rpy(9.0, 0.0, 0.0)])[0]
    assert (off.ok, off.reason_code, off.final) == (False, "OFF_MAP", False)
    boxed = rasterize(World([ground(), box((3.0, 0.0, 0.2), (0.3, 0.16, 0.4))]), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    v = _timed_check(planner, boxed, start, [Pose.from_xyz_rpy(3.0, 0.0, 0.0)])
    assert (v[0].code, v[0].reason_code, v[0].final) == ("INVALID_GOAL", "NO_FOOTHOLD", True), v[0]
    cliff = rasterize(make_world("cliff_goal"), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    near = Feet.from_pose(Pose.from_xyz_rpy(0.3, 0.0, 0.0), 0.22)
    v = _timed_check(planner, cliff, near, [Pose.from_xyz_rpy(3.0, 0.0, -1.0)])
    assert (v[0].code, v[0].reason_code, v[0].final) == ("NO_SOLUTION", "NO_PATH", True), v[0]
    assert "cut off" in v[0].reason


def test_a_goal_foot_short_of_support_only_by_unscanned_ground_is_unmapped_not_final(planner):
    """The mixed demo's goal foot lay 17 % over cells not scanned yet (support 0.83): that is ground a scan may yet
    show, so the verdict stays open (UNMAPPED), where a foot over a real hole is refused for good."""
    start = Feet.from_pose(Pose.from_xyz_rpy(1.2, 0.0, 0.0), 0.22)
    flat = rasterize(World([ground()]), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    r, c = np.mgrid[0:flat.shape[0], 0:flat.shape[1]]
    x, y = flat.cell_centers(r, c)
    flat.height[(x > 3.08) & (y < 0.0)] = np.nan  # the far end of the right goal foot (x 2.87 .. 3.13)
    v = check_goals(planner, flat, start, [Pose.from_xyz_rpy(3.0, 0.0, 0.0)])[0]
    assert (v.ok, v.reason_code, v.final) == (False, "UNMAPPED", False), v


def test_unmapped_ground_leaves_the_verdict_open_and_diagnose_sees_past_a_near_edge(planner):
    """A goal on ground not scanned yet is refused, not for good; a cliff seen only from afar might still be a
    slope. At the cliff's edge the connectivity check counts the start as on both sides: ``diagnose`` does not."""
    cliff = rasterize(make_world("cliff_goal"), 0.02, (-1.0, 5.0), (-2.0, 2.0))
    rows, cols = (a.ravel() for a in np.mgrid[0:cliff.shape[0], 0:cliff.shape[1]])
    cx, _ = cliff.cell_centers(rows, cols)
    hidden = cliff.copy()
    drop = (cx > 1.8) & (cx < 2.5)  # the foot of the cliff, as wide as the lane: unscanned
    hidden.height[rows[drop], cols[drop]] = np.nan
    near = Feet.from_pose(Pose.from_xyz_rpy(0.3, 0.0, 0.0), 0.22)
    v = _timed_check(planner, hidden, near, [Pose.from_xyz_rpy(3.0, 0.0, -1.0), Pose.from_xyz_rpy(2.2, 0.0, -1.0)])
    assert (v[0].reason_code, v[0].final) == ("NO_PATH", False), v[0]
    assert (v[1].reason_code, v[1].final) == ("UNMAPPED", False), v[1]
    edge = Feet.from_pose(Pose.from_xyz_rpy(1.5, 0.0, 0.0), 0.22)
    assert _timed_check(planner, cliff, edge, [Pose.from_xyz_rpy(3.0, 0.0, -1.0)], diagnose=False)[0].ok
    v = _timed_check(planner, cliff, edge, [Pose.from_xyz_rpy(3.0, 0.0, -1.0)])
    assert (v[0].ok, v[0].reason_code, v[0].final) == (False, "NO_PATH", True), v[0]


def test_a_pen_scanned_on_the_way_is_enclosed_despite_the_shadows_of_its_walls(planner):
    """Scanned on the way to the stance nearest the goal, 0.3 m before the pen, the walls hide strips of ground
    inside and behind the pen (stairs could hide there); the goal is still found closed in."""
    from services.terrain.build import build_map_from_scans
    world = make_world("pen_goal")
    terrain = build_map_from_scans(world, [(0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (1.9, 0.0, 0.0, 0.0)])
    behind = np.isnan(terrain.heights_at([[x, 0.0] for x in np.arange(3.8, 4.4, 0.02)]))
    assert behind.mean() > 0.5  # the shadow behind the far wall
    start = Feet.from_pose(Pose.from_xyz_rpy(1.9, 0.0, 0.0), 0.22)
    v = _timed_check(planner, terrain, start, [Pose.from_xyz_rpy(3.0, 0.0, 0.0)])
    assert (v[0].reason_code, v[0].final) == ("ENCLOSED", True), v[0]
