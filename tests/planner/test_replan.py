"""Replanning part of a plan: what is planned and how the new steps replace the old ones."""
import pytest

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from services.planner.replan import merge, segment


def walk(n: int) -> StepPlan:
    start = Feet(Foot("left", Pose.from_xyz_rpy(0, 0.11)), Foot("right", Pose.from_xyz_rpy(0, -0.11)))
    steps = [Step(i, Foot("right" if i % 2 == 0 else "left", Pose.from_xyz_rpy(0.25 * (i + 1),
                                                                              -0.11 if i % 2 == 0 else 0.11)))
             for i in range(n)]
    return StepPlan(id="w", start=start, goal=Feet(steps[-1].foot if n % 2 == 0 else steps[-2].foot,
                                                   steps[-2].foot if n % 2 == 0 else steps[-1].foot), steps=steps)


def test_segment_between_two_steps():
    plan = walk(8)
    seg = segment(plan, 1, 5, None)
    assert seg.first_leg == "right" and seg.replaced == [2, 3, 4, 5]
    assert seg.start.left.pose.x == pytest.approx(0.5) and seg.start.right.pose.x == pytest.approx(0.25)
    assert seg.goal.left.pose.x == pytest.approx(1.5) and seg.goal.right.pose.x == pytest.approx(1.25)
    assert [s.index for s in seg.head] == [0, 1] and [s.index for s in seg.tail] == [6, 7]
    new = [Step(0, Foot("right", Pose.from_xyz_rpy(0.8, -0.11))), Step(1, Foot("left", Pose.from_xyz_rpy(1.1, 0.11))),
           Step(2, Foot("right", Pose.from_xyz_rpy(1.25, -0.11))), Step(3, Foot("left", Pose.from_xyz_rpy(1.5, 0.11)))]
    out = merge(plan, seg, new)
    assert [s.index for s in out.steps] == list(range(8))
    assert out.steps[2].foot.pose.x == pytest.approx(0.8) and out.steps[2].modified
    assert out.steps[6].foot.pose.x == pytest.approx(1.75) and not out.steps[6].modified


def test_new_steps_that_do_not_join_the_kept_ones_are_refused():
    plan = walk(8)
    seg = segment(plan, 1, 5, None)
    wrong_order = [Step(0, Foot("right", Pose.from_xyz_rpy(1.25, -0.11))),
                   Step(1, Foot("left", Pose.from_xyz_rpy(1.5, 0.11))),
                   Step(2, Foot("right", Pose.from_xyz_rpy(1.25, -0.11)))]
    with pytest.raises(ServiceError) as e:
        merge(plan, seg, wrong_order)
    assert e.value.code == ErrorCode.INCONSISTENT_STEP_PLAN


def test_locked_steps_inside_the_range_are_refused():
    plan = walk(8)
    plan.steps[3].locked = True
    with pytest.raises(ServiceError, match=r"\[3\] are locked"):
        segment(plan, 1, 5, None)
    assert segment(plan, 3, None, None).replaced == [4, 5, 6, 7]
