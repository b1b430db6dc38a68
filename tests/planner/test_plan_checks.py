"""Operator interaction: re-validating a plan after the terrain changed, and moving one step."""
from __future__ import annotations

import pytest

from common.model.messages import Pose, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from services.planner import plan_checks


@pytest.fixture
def planned(planner, flat_map, start_feet):
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.5, 0.0, 0.0), start=start_feet), flat_map)
    assert res.ok
    return res.plan


def test_update_plan_on_unchanged_terrain_keeps_the_plan_valid(planner, params, planned, flat_map):
    out = plan_checks.update_plan(planned, flat_map, params["default"], planner=planner)
    assert out["valid"] and out["invalid_steps"] == []
    assert out["cost"] == pytest.approx(planned.cost)
    assert [s.foot.pose.position.tolist() for s in out["plan"].steps] == \
        [s.foot.pose.position.tolist() for s in planned.steps]


def test_update_plan_flags_steps_on_a_new_obstacle_and_realigns_to_new_height(params, planned):
    s = planned.steps[3]
    world = World([ground(0.03), box((s.foot.pose.x, s.foot.pose.y, 0.1), (0.1, 0.1, 0.2))])
    changed = rasterize(world, 0.02, (-1.5, 4.5), (-2.0, 2.0))
    out = plan_checks.update_plan(planned, changed, params["default"], ["3d", "validity", "cost"])
    assert not out["valid"] and 3 in out["invalid_steps"]
    assert "3" in out["messages"]
    others = [st for st in out["plan"].steps if st.index not in out["invalid_steps"]]
    assert all(st.foot.pose.z == pytest.approx(0.03) for st in others)
    assert out["plan"].steps[3].valid is False


def test_edit_step_realigns_and_reports_neighbours(planner, params, planned):
    world = World([ground(), box((1.5, 0.0, 0.05), (1.0, 2.0, 0.1))])
    terrain = rasterize(world, 0.02, (-1.5, 4.5), (-2.0, 2.0))
    k = 2
    st = planned.steps[k]
    moved = Pose.from_xyz_rpy(1.3, st.foot.pose.y, 0.0, 0.0, 0.0, st.foot.pose.yaw)
    out = plan_checks.edit_step(planned, st.index, moved, terrain, params["default"], planner=planner)
    step = out["step"]
    assert step.modified and step.foot.pose.z == pytest.approx(0.1)
    assert set(out["neighbours"]) <= {str(st.index + 1), str(st.index + 2)}
    too_far = Pose.from_xyz_rpy(st.foot.pose.x + 1.2, st.foot.pose.y, 0.0)
    bad = plan_checks.edit_step(planned, st.index, too_far, terrain, params["default"], planner=planner)
    assert bad["valid"] is False and "reachable" in bad["messages"][str(st.index)]
    assert bad["neighbours"][str(st.index + 1)] is False


def test_edit_of_a_missing_step_and_unknown_mode_are_errors(params, planned, flat_map):
    with pytest.raises(ValueError):
        plan_checks.edit_step(planned, 99, Pose(), flat_map, params["default"])
    with pytest.raises(ValueError):
        plan_checks.update_plan(planned, flat_map, params["default"], ["teleport"])


def test_checking_a_plan_leaves_the_plugins_of_a_running_plan_alone(planner, params, planned, flat_map):
    """edit_step and update_plan run beside plans: preparing them for another map must not swap, say, the map
    a running plan's collision check reads."""
    shared = planner._snapshot.all()
    before = [dict(vars(p)) for p in shared]
    world = World([ground(), box((1.5, 0.0, 0.05), (1.0, 2.0, 0.1))])
    other_map = rasterize(world, 0.02, (-1.5, 4.5), (-2.0, 2.0))
    plan_checks.update_plan(planned, other_map, params["default"], planner=planner)
    plan_checks.edit_step(planned, planned.steps[1].index, planned.steps[1].foot.pose, other_map, params["default"],
                          planner=planner)
    for p, old in zip(shared, before, strict=True):
        changed = [k for k, v in vars(p).items() if k not in old or old[k] is not v]
        assert not changed, f"{p.name}: {changed}"
