"""Stitch a new step sequence onto a current one at a pivot step (the step controller's queue and the planner).

The new steps are moved by the rigid transform (x, y, z, yaw) that puts the new plan's pivot step onto the
current one, each new step is checked to be reachable from the one before it (from the pivot on) with the
reachability model of the plan's parameter set (``common.walking.reachability``, the planner's own rule), and
the result replaces every current step after the pivot; start times run on from the first kept step's. Nothing
is modified in place: on any error the caller's data is untouched and a ``StitchError`` names the step and the
problem.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Foot, Pose, Step, other_leg
from common.walking.reachability import ReachabilityModel
from common.walking.step_timing import TimingLimits, schedule, time_steps

PIVOT_MATCH_XY = 0.05
PIVOT_MATCH_YAW = 0.15


class StitchError(ServiceError):
    """A plan that cannot be stitched (inconsistent, unreachable, or not matching at the pivot)."""


@dataclass
class StitchResult:
    """The merged steps (sorted by index), the transform applied to the new steps and which indices changed."""

    steps: list[Step]
    transform: Pose
    pivot: int
    replaced: list[int] = field(default_factory=list)
    added: list[int] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)


def _finite_step(step: Step) -> bool:
    vals = list(step.foot.pose.position) + list(step.foot.pose.orientation) + [step.step_duration, step.swing_height]
    return all(math.isfinite(float(v)) for v in vals) and float(np.linalg.norm(step.foot.pose.orientation)) > 1e-9


def validate_steps(steps: Iterable[Step], what: str = "plan") -> list[Step]:
    """The steps if their indices are consecutive, legs alternate and every pose is finite; StitchError otherwise."""
    out = list(steps)
    for i, s in enumerate(out):
        if not _finite_step(s):
            raise StitchError(ErrorCode.INVALID_STEP, f"{what} step {s.index} has a non-finite pose, step duration "
                              f"or swing height", f"steps/{i}")
        if s.step_duration < 0.0:
            raise StitchError(ErrorCode.INVALID_STEP, f"{what} step {s.index} has a negative step duration",
                              f"steps/{i}/step_duration")
    for i, (a, b) in enumerate(zip(out, out[1:])):
        if b.index != a.index + 1:
            raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                              f"{what} has a gap in its step indices: {a.index} is followed by {b.index}",
                              f"steps/{i + 1}/index")
        if a.foot.leg == b.foot.leg:
            raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                              f"{what} steps {a.index} and {b.index} both move the {a.foot.leg} foot",
                              f"steps/{i + 1}/foot/leg")
    return out


def pivot_transform(target: Pose, source: Pose) -> Pose:
    """The gravity-aligned transform T (x, y, z, yaw) with T * source = target in position and yaw."""
    dyaw = float(geo.wrap_angle(target.yaw - source.yaw))
    q = geo.quat_from_yaw(dyaw)
    t = target.position - geo.rotate(q, source.position)
    return Pose(t, q)


def apply_transform(transform: Pose, step: Step) -> Step:
    """A copy of ``step`` with its foot pose and its swing path (world points) moved by ``transform``; its support
    polygon is in the foot's frame and moves with it."""
    out = step.copy()
    out.foot = Foot(step.foot.leg, transform.compose(step.foot.pose))
    if out.swing_path:
        ident = Pose().orientation
        out.swing_path = [transform.compose(Pose(np.asarray(p, float), ident)).position.tolist()
                          for p in out.swing_path]
    return out


def check_reachable(stance: Step | Foot, swing: Step | Foot, reach: ReachabilityModel) -> str | None:
    """Why ``swing`` cannot follow ``stance`` (None if it can), by the parameter set's reachability model."""
    return reach.why_not(stance, swing)


def check_steps_reachable(steps: list[Step], reach: ReachabilityModel, start: Feet | None = None,
                          what: str = "plan", stance: Step | None = None, first_path: int = 0) -> None:
    """StitchError (INVALID_STEP) naming the first step that cannot follow the one before it.

    The first step is checked from ``stance`` (a queued pivot) or else from the other foot of ``start``;
    ``first_path`` is the position of ``steps[0]`` in the request's ``steps`` (for the error's path)."""
    if not steps:
        return
    first = stance if stance is not None else (start[other_leg(steps[0].foot.leg)] if start is not None else None)
    bad = reach.first_unreachable(steps, first)
    if bad is None:
        return
    pos, why = bad
    if pos > 0:
        src = f"step {steps[pos - 1].index}"
    else:
        src = f"the pivot step {stance.index}" if stance is not None else "the start stance"
    raise StitchError(ErrorCode.INVALID_STEP, f"{what} step {steps[pos].index} is not reachable from {src}: {why}",
                      f"steps/{first_path + pos}")


def stitch_steps(current: Mapping[int, Step], new_steps: Iterable[Step], first_changeable: int,
                 reach: ReachabilityModel | None, what: str = "new plan",
                 same_pivot_when_overtaken: bool = True) -> StitchResult:
    """Merge ``new_steps`` into ``current`` (steps by index) at pivot max(first_changeable, first new index).

    The current pivot step is kept; the new steps after it are transformed onto it, checked for reachability
    from the pivot on with ``reach`` (None: not checked) and replace every current step after the pivot.
    Steps before the pivot never change. Raises StitchError without touching the inputs.
    With ``same_pivot_when_overtaken`` (the step controller's case), a plan whose first steps were already sent
    is only accepted if its step at the pivot is the queued one: otherwise another step would be snapped onto it.
    """
    new = validate_steps(new_steps, what)
    if not new:
        raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN, f"{what} has no steps", "steps")
    pivot = max(int(first_changeable), new[0].index)
    new_by_index = {s.index: s for s in new}
    if pivot not in new_by_index:
        raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                          f"{what} does not contain the pivot step {pivot} (it holds steps {new[0].index}.."
                          f"{new[-1].index}; steps before {first_changeable} can no longer change)", "steps")
    if pivot not in current:
        held = f"{min(current)}..{max(current)}" if current else "none"
        raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                          f"the current steps do not contain the pivot step {pivot} (they hold {held})", "steps")
    old_pivot, new_pivot = current[pivot], new_by_index[pivot]
    if same_pivot_when_overtaken and pivot > new[0].index:
        dxy = float(np.linalg.norm(old_pivot.foot.pose.position[:2] - new_pivot.foot.pose.position[:2]))
        dyaw = abs(float(geo.wrap_angle(old_pivot.foot.pose.yaw - new_pivot.foot.pose.yaw)))
        if dxy > PIVOT_MATCH_XY or dyaw > PIVOT_MATCH_YAW:
            raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                              f"{what} starts at step {new[0].index} but steps before {pivot} were already sent, and "
                              f"its step {pivot} is {dxy:.3f} m / {dyaw:.3f} rad from the queued one, so it is not the "
                              f"same step; replan from step {pivot}", "steps")
    if old_pivot.foot.leg != new_pivot.foot.leg:
        raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN,
                          f"wrong foot at the pivot step {pivot}: {what} moves the {new_pivot.foot.leg} foot, the "
                          f"current steps move the {old_pivot.foot.leg} foot", f"steps/{new.index(new_pivot)}/foot/leg")
    transform = pivot_transform(old_pivot.foot.pose, new_pivot.foot.pose)
    tail = [apply_transform(transform, s) for s in new if s.index > pivot]
    if tail and reach is not None:
        check_steps_reachable(tail, reach, what=what, stance=old_pivot,
                              first_path=new.index(new_by_index[tail[0].index]))
    kept = [current[i].copy() for i in sorted(current) if i <= pivot]
    for s in tail:
        s.modified = s.index in current
    old_after = {i for i in current if i > pivot}
    new_after = {s.index for s in tail}
    schedule(kept + tail, kept[0].start_time)
    return StitchResult(steps=kept + tail, transform=transform, pivot=pivot,
                        replaced=sorted(old_after & new_after), added=sorted(new_after - old_after),
                        removed=sorted(old_after - new_after))


def stitch_plans(current: Any, new: Any, first_changeable: int, reach: ReachabilityModel | None,
                 timing: TimingLimits | None = None) -> Any:
    """A new StepPlan: ``new`` stitched onto ``current`` at the pivot; its goal moved by the same transform; the
    step after the pivot re-timed from where its foot now lifts off (with ``timing``), the start times and total
    duration from the first step on.

    The operator's stitch: ``new`` may be made in any frame and start before the pivot.
    """
    from common.model.messages import StepPlan

    res = stitch_steps({s.index: s for s in validate_steps(current.steps, "current plan")}, new.steps,
                       first_changeable, reach, same_pivot_when_overtaken=False)
    goal = None
    if new.goal is not None:
        goal = Feet(Foot("left", res.transform.compose(new.goal.left.pose)),
                    Foot("right", res.transform.compose(new.goal.right.pose)))
    out = StepPlan.from_dict(new.to_dict())
    out.start = current.start.copy() if current.start is not None else None
    out.goal = goal
    out.steps = res.steps
    out.cost = float(sum(s.cost for s in res.steps))
    if timing is not None:
        time_steps(out.steps, out.start, timing, only={res.pivot + 1})
    t0 = out.steps[0].start_time if out.steps else 0.0
    out.total_duration = schedule(out.steps, t0) - t0
    return out
