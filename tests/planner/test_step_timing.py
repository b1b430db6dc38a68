"""Per-step timing: swing time from the swing path's length at the robot's foot speed, within its limits; start
times and the plan's total; edited, re-aligned and stitched plans are re-timed by the same rule."""
from __future__ import annotations

import pytest

from common.model.messages import Feet, Foot, Pose, Step, StepPlan, StepPlanRequest
from common.walking.reachability import ReachabilityModel
from common.walking.step_timing import TimingLimits, swing_length, time_plan, time_step
from common.walking.stitching import stitch_plans
from services.planner import plan_checks
from services.planner.planner import Planner

ROBOTS = ("default", "thormang3", "small_humanoid")


def _limits(params, name: str) -> TimingLimits:
    return TimingLimits.from_params(params[name])


def assert_timed(plan: StepPlan, limits: TimingLimits) -> None:
    """Every step within the limits, step = swing + transfer, start times one after the other, total = sum."""
    t = 0.0
    for s in plan.steps:
        assert limits.min_swing - 1e-9 <= s.swing_duration <= limits.max_swing + 1e-9, s
        assert s.transfer_duration == pytest.approx(limits.transfer)
        assert s.step_duration == pytest.approx(s.swing_duration + s.transfer_duration)
        assert s.start_time == pytest.approx(t)
        t += s.step_duration
    assert plan.total_duration == pytest.approx(sum(s.step_duration for s in plan.steps))
    assert plan.total_duration == pytest.approx(t)


def test_every_shipped_robot_has_sane_timing_limits(params):
    for name in ROBOTS:
        lim = _limits(params, name)
        assert 0 < lim.min_swing < lim.max_swing and lim.max_foot_speed > 0 and lim.transfer >= 0, name
        assert params[name].get("step/sway_duration", None) is None  # replaced by step/transfer_duration


def test_a_long_step_onto_a_riser_takes_longer_than_a_shuffle(params):
    lim = _limits(params, "default")
    shuffle = Step(0, Foot("left", Pose.from_xyz_rpy(0.05, 0.11, 0.0)), swing_height=0.10)
    stride = Step(0, Foot("left", Pose.from_xyz_rpy(0.76, 0.11, 0.20)), swing_height=0.10)
    time_step(shuffle, (0.0, 0.11, 0.0), lim)
    time_step(stride, (0.0, 0.11, 0.0), lim)
    assert shuffle.swing_duration == pytest.approx(lim.min_swing)  # 0.25 m of path: clamped up to the minimum
    assert stride.swing_duration > shuffle.swing_duration + 0.2
    assert stride.swing_duration == pytest.approx(swing_length((0, 0.11, 0), (0.76, 0.11, 0.2), 0.1)
                                                  / lim.max_foot_speed)
    high = Step(0, Foot("left", Pose.from_xyz_rpy(0.76, 0.11, 0.20)), swing_height=0.30)
    time_step(high, (0.0, 0.11, 0.0), lim)
    assert high.swing_duration > stride.swing_duration  # a higher apex is a longer path
    path = [[0.0, 0.11, 0.0], [0.0, 0.11, 0.5], [0.76, 0.11, 0.5], [0.76, 0.11, 0.2]]  # a planned swing path
    assert swing_length((0, 0.11, 0), (0.76, 0.11, 0.2), 0.1, path) == pytest.approx(0.5 + 0.76 + 0.3)


@pytest.mark.parametrize("name", ROBOTS)
def test_planned_steps_are_timed_within_the_robots_limits(name, params, flat_map, start_feet):
    p = Planner()
    p.load(params[name])
    reach = max(params[name].get("step_range/x"))
    goal = Pose.from_xyz_rpy(6 * reach, 0.0, 0.0)
    res = p.plan(StepPlanRequest(goal=goal, start=start_feet, max_planning_time=10.0), flat_map)
    assert res.ok, res.message
    assert len(res.plan.steps) >= 4
    assert_timed(res.plan, _limits(params, name))
    assert res.plan.to_dict()["total_duration"] == pytest.approx(res.plan.total_duration)


def test_the_planner_gives_a_long_step_more_time_than_a_short_one(planner, params, flat_map, start_feet):
    lim = _limits(params, "default")
    short = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(0.12, 0.0, 0.0), start=start_feet), flat_map)
    long = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start_feet), flat_map)
    assert short.ok and long.ok

    def travel(plan: StepPlan) -> list[tuple[float, float]]:
        last = {"left": plan.start.left.pose.position, "right": plan.start.right.pose.position}
        out = []
        for s in plan.steps:
            out.append((float(((s.foot.pose.position - last[s.foot.leg])[:2] ** 2).sum() ** 0.5), s.swing_duration))
            last[s.foot.leg] = s.foot.pose.position
        return out

    longest_short = max(travel(short.plan))
    longest_long = max(travel(long.plan))
    assert longest_long[0] > longest_short[0] + 0.3
    assert longest_long[1] > longest_short[1] + 0.1
    assert_timed(short.plan, lim)
    assert_timed(long.plan, lim)
    assert long.plan.total_duration > short.plan.total_duration


def test_an_edited_step_is_re_timed(planner, params, flat_map, start_feet):
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=start_feet), flat_map)
    plan = res.plan
    k = 2
    s = plan.steps[k]
    before = s.swing_duration
    moved = Pose.from_xyz_rpy(s.foot.pose.x - 0.15, s.foot.pose.y, 0.0, yaw=s.foot.pose.yaw)
    out = plan_checks.edit_step(plan, s.index, moved, flat_map, params["default"], planner=planner)
    edited = out["plan"]
    assert edited.steps[k].swing_duration < before  # a shorter step now
    assert edited.steps[k + 2].swing_duration > plan.steps[k + 2].swing_duration  # the next one of that foot longer
    assert_timed(edited, _limits(params, "default"))
    checked = plan_checks.update_plan(edited, flat_map, params["default"], planner=planner)["plan"]
    assert_timed(checked, _limits(params, "default"))


def test_a_stitched_plan_runs_its_start_times_on_and_re_times_the_step_after_the_pivot(params):
    lim = _limits(params, "default")
    start = Feet.from_pose(Pose(), 0.22)

    def walk(xs: list[float], first: int = 0) -> StepPlan:
        steps = [Step(first + i, Foot("left" if (first + i) % 2 == 0 else "right",
                                      Pose.from_xyz_rpy(x, 0.11 if (first + i) % 2 == 0 else -0.11)))
                 for i, x in enumerate(xs)]
        return time_plan(StepPlan(start=start, steps=steps), lim)

    current = walk([0.3, 0.6, 0.9, 1.2, 1.5])
    new = walk([0.6, 0.95, 1.2, 1.45], first=1)  # from the pivot, step 1, on
    # planned as if the left foot stood at 0.85 before the pivot; it stands at 0.3 (current step 0)
    new.start = Feet(Foot("left", Pose.from_xyz_rpy(0.85, 0.11)), Foot("right", Pose.from_xyz_rpy(0.0, -0.11)))
    time_plan(new, lim)
    out = stitch_plans(current, new, 1, ReachabilityModel.from_params(params["default"]), lim)
    assert [s.index for s in out.steps] == [0, 1, 2, 3, 4]
    assert_timed(out, lim)
    fresh = Step(2, out.steps[2].foot.copy(), swing_height=out.steps[2].swing_height)
    time_step(fresh, current.steps[0].foot.pose.position, lim)  # lifts off at 0.3, lands at 0.95
    assert out.steps[2].swing_duration == pytest.approx(fresh.swing_duration)
    assert out.steps[2].swing_duration > new.steps[1].swing_duration + 0.1  # 0.65 m of travel, not 0.1 m



def test_a_replanned_segment_re_times_the_kept_step_after_it(params):
    from services.planner.replan import merge, segment
    lim = _limits(params, "default")
    start = Feet(Foot("left", Pose.from_xyz_rpy(0, 0.11)), Foot("right", Pose.from_xyz_rpy(0, -0.11)))
    steps = [Step(i, Foot("right" if i % 2 == 0 else "left", Pose.from_xyz_rpy(0.25 * (i + 1),
                                                                              -0.11 if i % 2 == 0 else 0.11)))
             for i in range(8)]
    plan = time_plan(StepPlan(id="w", start=start, steps=steps), lim)
    seg = segment(plan, 1, 5, None)
    new = time_plan(StepPlan(start=seg.start, steps=[
        Step(0, Foot("right", Pose.from_xyz_rpy(0.8, -0.11))), Step(1, Foot("left", Pose.from_xyz_rpy(1.1, 0.11))),
        Step(2, Foot("right", Pose.from_xyz_rpy(1.0, -0.11))), Step(3, Foot("left", Pose.from_xyz_rpy(1.5, 0.11)))]),
        lim)
    out = merge(plan, seg, new.steps, lim)
    assert_timed(out, lim)
    fresh = Step(6, out.steps[6].foot.copy(), swing_height=out.steps[6].swing_height)
    time_step(fresh, (1.0, -0.11, 0.0), lim)  # step 6 now lifts off at the new step 4's 1.0, not 1.25
    assert out.steps[6].swing_duration == pytest.approx(fresh.swing_duration)
    assert out.steps[6].swing_duration > plan.steps[6].swing_duration


def test_a_plan_through_waypoints_is_timed_across_its_stretches(planner, params, flat_map, start_feet):
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(2.4, 0.0, 0.0), start=start_feet,
                          waypoints=[Pose.from_xyz_rpy(1.2, 0.3, 0.0)], max_planning_time=4.0)
    res = planner.plan(req, flat_map)
    assert res.ok, res.message
    assert res.plan.data["waypoint_steps"]
    assert_timed(res.plan, _limits(params, "default"))
