"""The step queue and stitching: merge at the pivot, transform, reachability, refusals leave the queue unchanged."""
from __future__ import annotations

import math

import pytest

from common.model.messages import Foot, Pose
from common.pluginlib.config import parameter_sets
from common.walking.reachability import ReachabilityModel
from common.walking.step_queue import StepQueue
from common.walking.stitching import StitchError, check_reachable, stitch_plans
from tests.step_control.sc_helpers import straight_plan

REACH = ReachabilityModel.from_params(parameter_sets()["default"])


def _poses(q: StepQueue) -> list[tuple[int, str, float, float]]:
    return [(s.index, s.foot.leg, round(s.foot.pose.x, 6), round(s.foot.pose.y, 6)) for s in q.steps()]


def test_load_keys_steps_by_index():
    q = StepQueue()
    assert q.load(straight_plan(6).steps) == [0, 1, 2, 3, 4, 5]
    assert len(q) == 6 and q.first_index == 0 and q.last_index == 5
    assert q.get(3).foot.leg == "right" and q.get(9) is None
    assert q.remove_through(1) == 2 and q.first_index == 2


def test_stitch_moves_new_plan_onto_queued_pivot():
    q = StepQueue()
    q.load(straight_plan(8).steps)
    new = straight_plan(6, first_index=4, x0=10.0, y0=3.0)  # same legs at the same indices, far away
    res = q.stitch(new.steps, first_changeable=4, reach=REACH)
    assert res.pivot == 4
    assert q.indices() == list(range(10))
    assert _poses(q)[:5] == [(i, s.foot.leg, round(s.foot.pose.x, 6), round(s.foot.pose.y, 6))
                             for i, s in enumerate(straight_plan(8).steps[:5])]
    # after the pivot the walk continues 0.25 m per step from the queued pivot at x = 1.25
    for s in q.steps()[5:]:
        assert s.foot.pose.x == pytest.approx(1.25 + 0.25 * (s.index - 4))
        assert abs(s.foot.pose.y) == pytest.approx(0.11)
    assert res.replaced == [5, 6, 7] and res.added == [8, 9] and res.removed == []
    assert all(s.modified for s in q.steps() if s.index in (5, 6, 7))


def test_stitch_with_yaw_rotates_the_tail():
    q = StepQueue()
    q.load(straight_plan(6).steps)
    new = straight_plan(4, first_index=2)
    for s in new.steps:  # rotate the whole new plan by 90 degrees about the origin
        p = s.foot.pose
        s.foot = Foot(s.foot.leg, Pose.from_xyz_rpy(-p.y, p.x, 0.0, yaw=math.pi / 2))
    q.stitch(new.steps, first_changeable=2, reach=REACH)
    s3 = q.get(3)
    assert s3.foot.pose.x == pytest.approx(1.0) and s3.foot.pose.yaw == pytest.approx(0.0, abs=1e-9)


def test_a_stitched_step_keeps_its_swing_path_under_its_foot():
    """The tail moves onto the queued pivot, and each step's swing path moves with it: it still starts above where
    the foot lifts off and ends where it lands."""
    q = StepQueue()
    q.load(straight_plan(6).steps)
    new = straight_plan(4, first_index=2, x0=10.0, y0=3.0)
    prev = {}
    for s in new.steps:
        p = s.foot.pose
        start = prev.get(s.foot.leg, (p.x - 0.5, p.y))
        s.swing_path = [[start[0], start[1], 0.0], [start[0], start[1], 0.05], [p.x, p.y, 0.05], [p.x, p.y, 0.0]]
        prev[s.foot.leg] = (p.x, p.y)
    q.stitch(new.steps, first_changeable=2, reach=REACH)
    for s in q.steps()[3:]:
        end = s.swing_path[-1]
        assert end[0] == pytest.approx(s.foot.pose.x) and end[1] == pytest.approx(s.foot.pose.y)
        assert s.swing_path[1][2] == pytest.approx(0.05)


def test_shorter_plan_drops_queued_steps_beyond_it():
    q = StepQueue()
    q.load(straight_plan(10).steps)
    res = q.stitch(straight_plan(3, first_index=3, first_leg="right").steps, first_changeable=3, reach=REACH)
    assert q.indices() == [0, 1, 2, 3, 4, 5] and res.removed == [6, 7, 8, 9]


def test_plan_starting_before_first_changeable_pivots_at_first_changeable():
    q = StepQueue()
    q.load(straight_plan(8).steps)
    res = q.stitch(straight_plan(10).steps, first_changeable=5, reach=REACH)
    assert res.pivot == 5 and q.indices() == list(range(10))


@pytest.mark.parametrize("mutate, message", [
    (lambda p: p.steps.pop(2), "gap in its step indices: 5 is followed by 7"),
    (lambda p: [setattr(s, "foot", Foot("right" if s.foot.leg == "left" else "left", s.foot.pose)) for s in p.steps],
     "wrong foot at the pivot step 4: new plan moves the right foot"),
    (lambda p: p.steps[1].foot.pose.position.__setitem__(0, float("nan")), "step 5 has a non-finite pose"),
    (lambda p: p.steps[1].foot.pose.orientation.__setitem__(3, float("inf")), "step 5 has a non-finite pose"),
    (lambda p: setattr(p.steps[1], "foot", Foot("left", p.steps[1].foot.pose)), "both move the left foot"),
])
def test_bad_plans_are_refused_and_queue_unchanged(mutate, message):
    q = StepQueue()
    q.load(straight_plan(8).steps)
    before = _poses(q)
    new = straight_plan(6, first_index=4)
    mutate(new)
    with pytest.raises(StitchError) as e:
        q.stitch(new.steps, first_changeable=4, reach=REACH)
    assert message in e.value.message
    assert _poses(q) == before


def test_unreachable_step_across_pivot_is_refused():
    q = StepQueue()
    q.load(straight_plan(8).steps)
    before = _poses(q)
    new = straight_plan(6, first_index=4)
    new.steps[1].foot.pose.position[0] += 0.5  # a 0.75 m stride after the pivot
    with pytest.raises(StitchError) as e:
        q.stitch(new.steps, first_changeable=4, reach=REACH)
    assert "step 5 is not reachable from the pivot step 4" in e.value.message
    assert "outside the step polygon of parameter set 'default'" in e.value.message
    assert _poses(q) == before
    q.stitch(new.steps, first_changeable=4, reach=None)  # unchecked: stitching/check_reachability false
    assert q.get(5).foot.pose.x == pytest.approx(2.0)


def test_pivot_missing_from_plan_or_queue():
    q = StepQueue()
    q.load(straight_plan(4).steps)
    with pytest.raises(StitchError, match="does not contain the pivot step 6"):
        q.stitch(straight_plan(3, first_index=2).steps, first_changeable=6, reach=REACH)
    with pytest.raises(StitchError, match="current steps do not contain the pivot step 5"):
        q.stitch(straight_plan(3, first_index=5, first_leg="right").steps, first_changeable=5, reach=REACH)
    assert q.indices() == [0, 1, 2, 3]


def test_reachability_limits():
    stance = Foot("right", Pose.from_xyz_rpy(0, -0.11))
    assert check_reachable(stance, Foot("left", Pose.from_xyz_rpy(0.25, 0.11)), REACH) is None
    assert "step polygon" in check_reachable(stance, Foot("left", Pose.from_xyz_rpy(0.25, -0.2)), REACH)
    assert "relative yaw" in check_reachable(stance, Foot("left", Pose.from_xyz_rpy(0.25, 0.11, yaw=0.6)), REACH)
    assert "step height" in check_reachable(stance, Foot("left", Pose.from_xyz_rpy(0.25, 0.11, 0.3)), REACH)


def test_stitch_plans_moves_goal_too():
    cur = straight_plan(6)
    new = straight_plan(5, first_index=3, x0=5.0, first_leg="right")
    out = stitch_plans(cur, new, 3, REACH)
    assert [s.index for s in out.steps] == list(range(8))
    assert out.goal.left.pose.x == pytest.approx(out.steps[-1].foot.pose.x)
    assert out.is_consistent() == (True, "")


def test_plan_overtaken_by_the_walk_is_refused_unless_its_pivot_is_the_queued_step():
    """A replan that starts at a step already sent must not have another step snapped onto the queued pivot."""
    q = StepQueue()
    q.load(straight_plan(8).steps)
    before = _poses(q)
    late = straight_plan(5, first_index=3, x0=0.75, first_leg="right")   # step 3 where the queue has it
    for s in late.steps:
        s.foot.pose.position[0] += 0.12 * (s.index - 3)   # but longer strides after it
    with pytest.raises(StitchError, match="not the same step; replan from step 4"):
        q.stitch(late.steps, first_changeable=4, reach=REACH)
    assert _poses(q) == before
    same = straight_plan(5, first_index=3, x0=0.75, first_leg="right")  # the queued steps: the prefix is dropped
    res = q.stitch(same.steps, first_changeable=4, reach=REACH)
    assert res.pivot == 4 and q.indices() == list(range(8))


def test_reachability_limits_are_inclusive_despite_rounding():
    stance = Foot("right", Pose.from_xyz_rpy(0.0, -0.11, 0.0))
    swing = Foot("left", Pose.from_xyz_rpy(0.38 + 1e-9, -0.11 + 0.20, 0.0))   # the polygon's front vertex
    assert check_reachable(stance, swing, REACH) is None
