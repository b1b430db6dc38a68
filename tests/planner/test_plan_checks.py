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
    assert step.swing_path[-1] == pytest.approx(step.foot.pose.position.tolist())  # its swing planned again
    assert max(p[2] for p in step.swing_path) >= 0.1 + 0.04
    assert out["plan"].steps[k + 2].swing_path[0] == pytest.approx(step.foot.pose.position.tolist())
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



def test_update_plan_rejects_a_sole_whose_corner_is_on_a_box(params):
    """flat_late_box, seed 3: a right foot turned 11 degrees put its front corner 1.4 cm onto a 0.35 m box. The
    contact samples (cell centres of a 6 x 4 grid, 2 cm in from the edge) all missed the box; the sole's outline
    must find it. With the box 5 cm further on, the same step is fine."""
    from common.model.messages import Feet, Foot, Step, StepPlan
    yaw = -0.19635

    def foot(leg: str, x: float, y: float) -> Foot:
        return Foot(leg, Pose.from_xyz_rpy(x, y, 0.0, 0.0, 0.0, yaw))

    plan = StepPlan(id="corner", start=Feet(foot("left", 1.36, 0.48), foot("right", 1.16, 0.16)),
                    steps=[Step(index=0, foot=foot("right", 1.20, 0.26))])
    for x, ok in ((1.45, False), (1.50, True)):
        world = World([ground(), box((x, -0.03, 0.175), (0.30, 0.50, 0.35))])
        out = plan_checks.update_plan(plan, rasterize(world, 0.02, (-1.5, 4.5), (-2.0, 2.0)), params["default"],
                                      ["3d", "validity"])
        assert out["valid"] is ok, (x, out["messages"])
        if not ok:
            assert "into the sole" in out["messages"]["0"]


def test_plans_keep_their_margins_so_their_own_re_check_passes_after_the_map_moves(planner, params, start_feet):
    """The search keeps terrain ``collision_margin`` clear of the soles and plans ``support_margin`` over the
    minimal support: its plan past a box still passes the bare re-check when the box has grown by a map cell
    towards the path, and no step is planned at the bare minimum."""
    world = World([ground(), box((1.2, -0.45, 0.175), (0.30, 0.40, 0.35))])
    near = rasterize(world, 0.02, (-1.5, 4.5), (-2.0, 2.0))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.5, -0.12, 0.0), start=start_feet), near)
    assert res.ok
    limits = plan_checks.ContactLimits.from_params(params["default"])
    assert all(s.support >= limits.planning().min_support - 1e-9 for s in res.plan.steps)
    grown = rasterize(World([ground(), box((1.2, -0.44, 0.175), (0.30, 0.42, 0.35))]), 0.02, (-1.5, 4.5), (-2.0, 2.0))
    out = plan_checks.update_plan(res.plan, grown, params["default"], ["3d", "validity"])
    assert out["valid"], out["messages"]


def test_a_plan_past_a_pillar_keeps_the_body_margin_so_its_re_check_passes_when_the_pillar_looks_nearer(
        planner, params, start_feet):
    """The search keeps ``upper_body/margin`` between the upper-body box and a tall obstacle, and the re-check
    tests the bare box: a queued step planned past a pillar stays valid when a newer scan shows the pillar a map
    cell nearer (on long_trail a step beside a corridor wall was refused so, and the robot stood there for good)."""
    def pillar(face_y: float):
        return rasterize(World([ground(), box((1.5, face_y + 0.2, 1.0), (0.4, 0.4, 2.0))]), 0.02, (-1.5, 4.5),
                         (-2.0, 2.0))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start_feet), pillar(0.54))
    assert res.ok, res.message
    out = plan_checks.update_plan(res.plan, pillar(0.52), params["default"], ["3d", "validity"])
    assert out["valid"], out["messages"]


def test_a_robot_the_map_shows_a_cell_into_a_wall_still_gets_a_first_step_away_from_it(planner, start_feet):
    """A newer scan shows the corridor's wall 5 cm inside the box the robot's body fills: the body stands there,
    so that is the sensor's error at the wall's face. The plan from that stance steps away from the wall instead of
    finding no first step at all (long_trail's walks ended so, standing beside a wall for good)."""
    wall = rasterize(World([ground(), box((2.0, 0.6 + 0.1, 1.0), (6.0, 0.2, 2.0))]), 0.02, (-1.5, 4.5),
                     (-2.0, 2.0))
    start = start_feet.__class__.from_pose(Pose.from_xyz_rpy(0.0, 0.1, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.5, -0.2, 0.0), start=start), wall)
    assert res.ok, res.message
    assert max(s.foot.pose.y for s in res.plan.steps[2:]) < 0.1, "the walk moves away from the wall"


def test_a_plan_from_a_stance_the_map_shows_in_a_wall_passes_its_checks_from_every_later_stance(planner, params,
                                                                                                start_feet):
    """Only the steps from the start stance leave out the map inside the body's box there: a later step that
    crossed that box would pass the plan but fail step control's check of the queue from a later stance, on the
    very map it was planned on (long_trail's walks were held so, replanning again and again)."""
    from common.model.messages import StepPlan
    from common.walking.goal_choice import stance_after

    wall = rasterize(World([ground(), box((2.0, 0.6 + 0.1, 1.0), (6.0, 0.2, 2.0))]), 0.02, (-1.5, 4.5),
                     (-2.0, 2.0))
    start = start_feet.__class__.from_pose(Pose.from_xyz_rpy(0.0, 0.1, 0.0), 0.22)
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.5, -0.2, 0.0), start=start), wall)
    assert res.ok, res.message
    steps = {s.index: s for s in res.plan.steps}
    for k in sorted(steps)[1:]:
        rest = StepPlan(id="queue", start=stance_after(steps, k - 1, start),
                        steps=[steps[i] for i in sorted(steps) if i >= k], data={"mode": "3d"})
        out = plan_checks.update_plan(rest, wall, params["default"], ("validity",), planner=planner)
        assert out["valid"], (k, out["messages"])
