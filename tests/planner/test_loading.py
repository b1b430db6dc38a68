"""Loading parameter and plugin sets: diff-based, all or nothing, clear errors; feet from poses."""
from __future__ import annotations

import math

import pytest

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.params import ParameterError
from common.pluginlib.plugins import PluginError
from services.planner.placement.feet_poses import feet_from_pose, first_moving_foot
from services.planner.planner import Planner


def test_swapping_sets_recreates_only_what_changed(params):
    p = Planner()
    first = p.load(params["default"])
    assert "reachability_polygon" in first.created
    report = p.load(params["rtr"])
    assert report.created == ["rotate_translate_rotate"]
    assert "reachability_polygon" in report.kept + report.reconfigured
    back = p.load(params["default"])
    assert back.removed == ["rotate_translate_rotate"]


def test_a_broken_set_is_refused_and_the_old_one_stays(params, flat_map, start_feet):
    p = Planner()
    p.load(params["default"])
    with pytest.raises(PluginError, match="unknown plugin set"):
        p.load(params["default"].merged({"plugin_set": "no_such_set"}))
    with pytest.raises(PluginError, match="parabol"):
        p.load(params["default"].merged({"plugin_set": "travel_time",
                                         "travel_time_step_cost_estimator": {"swing": {"parabol_a": 0}}}))
    with pytest.raises(ParameterError):
        p.load(params["default"].merged({"step_range": {"x": "wide"}}))
    assert p.params.name == "default"
    res = p.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.5, 0, 0), start=start_feet), flat_map)
    assert res.ok


def test_travel_time_and_classic_sets_plan(params, flat_map, start_feet):
    for name in ("travel_time", "classic"):
        p = Planner()
        p.load(params["default"].merged({"plugin_set": name}))
        res = p.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.5, 0, 0), start=start_feet), flat_map)
        assert res.ok, (name, res.message)


def test_feet_from_a_pose_and_the_first_foot():
    feet = feet_from_pose(Pose.from_xyz_rpy(1.0, 2.0, 0.3, 0.1, 0.2, math.pi / 2), 0.22)
    assert feet.left.pose.x == pytest.approx(1.0 - 0.11) and feet.right.pose.x == pytest.approx(1.0 + 0.11)
    assert feet.left.pose.rpy[:2] == pytest.approx([0.0, 0.0]) and feet.left.pose.z == 0.3
    start = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)
    g = lambda x, y, yaw=0.0: Feet.from_pose(Pose.from_xyz_rpy(x, y, 0, 0, 0, yaw), 0.22)
    assert first_moving_foot(start, g(2, 1)) == "left"
    assert first_moving_foot(start, g(2, -1)) == "right"
    assert first_moving_foot(start, g(0, 0, 1.0)) == "left"
    assert first_moving_foot(start, g(0, 0, -1.0)) == "right"
    assert first_moving_foot(start, g(2, 1), "right") == "right"


def test_loading_builds_the_table_a_goal_between_two_yaw_bins_needs(params, flat_map, start_feet, tmp_path,
                                                                    monkeypatch):
    """Such a goal once built its own step table (about 1.2 s) inside the request's budget.

    The load reads the default set's tables from the shared cache (setup builds them; computing them took 50 s of
    a loaded run); the requests then find on disk nothing the load did not put in memory, as in a cache directory
    of their own."""
    from common.model.messages import Pose, StepPlanRequest
    from services.planner.heuristic import step_table, table_cache
    from services.planner.planner import Planner
    monkeypatch.setattr(table_cache, "_TABLES", {})
    planner = Planner()
    planner.load(params["default"])

    def refuse(spec):
        raise AssertionError(f"a request built a step table (goal bins {spec.goal_bins})")
    monkeypatch.setattr(step_table, "compute", refuse)
    load_or_compute = step_table.StepTable.load_or_compute

    def only_what_the_load_holds(spec, cache_dir, compute_missing=True):
        return load_or_compute(spec, tmp_path, compute_missing)
    monkeypatch.setattr(step_table.StepTable, "load_or_compute", staticmethod(only_what_the_load_holds))
    half_bin = 3.141592653589793 / 32
    for yaw in (0.0, half_bin - 0.0005, -half_bin + 0.0005):
        res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.2, 0.0, 0.0, 0.0, 0.0, yaw), start=start_feet,
                                           first_solution_only=True, max_planning_time=2.0), flat_map)
        assert res.ok, (yaw, res.message)
