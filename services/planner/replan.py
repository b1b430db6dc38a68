"""Replan part of a plan: from a step, to a step, or both, keeping every step outside that range (and so the
locked ones, which may not lie inside it).

``segment`` says what to plan (start stance, goal stance, the leg that moves first); ``merge`` puts the
planned steps in place of the old ones and renumbers what follows.
"""
from __future__ import annotations

from dataclasses import dataclass

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Foot, Pose, Step, StepPlan, other_leg
from common.walking.step_timing import TimingLimits, time_plan, time_steps


@dataclass
class Segment:
    """The part of a plan to plan again."""

    start: Feet
    goal: Feet | Pose
    first_leg: str
    head: list[Step]
    tail: list[Step]
    replaced: list[int]


def _stance_after(steps: list[Step], pos: int, start: Feet | None) -> Feet:
    """Both feet after the step at list position ``pos`` (the start stance for pos = -1)."""
    feet = {"left": start.left if start else None, "right": start.right if start else None}
    for s in steps[:pos + 1]:
        feet[s.foot.leg] = s.foot
    if feet["left"] is None or feet["right"] is None:
        raise ServiceError(ErrorCode.INCONSISTENT_STEP_PLAN, "the plan has no start stance for the feet before "
                                                             "its first steps", "/plan/start")
    return Feet(Foot("left", feet["left"].pose.copy()), Foot("right", feet["right"].pose.copy()))


def segment(plan: StepPlan, from_index: int | None, to_index: int | None, goal: Feet | Pose | None) -> Segment:
    """What to plan to replace the steps after ``from_index`` up to and including ``to_index``."""
    steps = sorted(plan.steps, key=lambda s: s.index)
    ok, why = plan.is_consistent()
    if not ok:
        raise ServiceError(ErrorCode.INCONSISTENT_STEP_PLAN, why, "/plan/steps")
    pos = {s.index: i for i, s in enumerate(steps)}
    for name, idx in (("from_index", from_index), ("to_index", to_index)):
        if idx is not None and idx not in pos:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"the plan has no step {idx}", f"/{name}")
    lo = pos[from_index] if from_index is not None else -1
    hi = pos[to_index] if to_index is not None else len(steps) - 1
    if hi <= lo:
        raise ServiceError(ErrorCode.INVALID_REQUEST, "to_index must come after from_index", "/to_index")
    inside = steps[lo + 1:hi + 1]
    locked = [s.index for s in inside if s.locked]
    if locked:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"step(s) {locked} are locked and lie in the part to replan; "
                                                      "unlock them or replan around them", "/plan/steps")
    start = _stance_after(steps, lo, plan.start)
    first_leg = other_leg(steps[lo].foot.leg) if lo >= 0 else steps[0].foot.leg
    if to_index is not None:
        target: Feet | Pose = _stance_after(steps, hi, plan.start)
    elif goal is not None:
        target = goal
    elif plan.goal is not None:
        target = plan.goal
    else:
        raise ServiceError(ErrorCode.INVALID_REQUEST, "no goal: give one or a plan with a goal", "/goal")
    return Segment(start, target, first_leg, steps[:lo + 1], steps[hi + 1:], [s.index for s in inside])


def merge(plan: StepPlan, seg: Segment, new_steps: list[Step], timing: TimingLimits | None = None) -> StepPlan:
    """``plan`` with the segment's steps replaced by ``new_steps`` and the rest renumbered consecutively; the first
    kept step after them re-timed from where its foot now lifts off (with ``timing``), start times and the total
    duration from the first step on."""
    first = seg.head[-1].index + 1 if seg.head else (plan.steps[0].index if plan.steps else 0)
    out = StepPlan.from_dict(plan.to_dict())
    merged = [s.copy() for s in seg.head]
    for i, s in enumerate(new_steps + [t.copy() for t in seg.tail]):
        s = s.copy()
        s.index = first + i
        merged.append(s)
    for s in merged[len(seg.head):len(seg.head) + len(new_steps)]:
        s.modified = True
    out.steps = merged
    ok, why = out.is_consistent()
    if not ok:
        raise ServiceError(ErrorCode.INCONSISTENT_STEP_PLAN,
                           f"the new steps do not join the kept ones ({why}); replan to another step", "/to_index")
    if isinstance(seg.goal, Feet) and not seg.tail:
        out.goal = seg.goal
    out.cost = float(sum(s.cost for s in merged))
    if timing is not None and seg.tail:
        time_steps(out.steps, out.start, timing, only={first + len(new_steps)})
    time_plan(out, None)
    return out
