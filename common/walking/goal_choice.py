"""Where a plan or a replan heads: candidate stances on the line to the goal, the ones the planner's goal check
accepts, and the stance a step sequence leaves the robot in."""
from __future__ import annotations

import math

from common.model.messages import Feet, Pose, Step, StepPlan, other_leg
from common.walking.navigation_link import NavigationLink, NavigationSettings

#: Most stretches of accepted stances one plan tries, farthest first, when the planner finds the farther cut off.
MAX_TARGETS = 4


def distance(a: Pose, b: Pose) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def candidates(origin: Pose, goal: Pose, spacing: float, min_advance: float) -> list[Pose]:
    """Stances on the line from ``origin`` to ``goal``, the goal first, every ``spacing`` back to ``min_advance``
    ahead of the origin (all with the goal's yaw)."""
    d = distance(origin, goal)
    if d <= min_advance:
        return [goal]
    out = [goal]
    k = 1
    while d - k * spacing >= min_advance - 1e-9:
        f = (d - k * spacing) / d
        out.append(Pose.from_xyz_rpy(origin.x + f * (goal.x - origin.x), origin.y + f * (goal.y - origin.y),
                                     goal.z, yaw=goal.yaw))
        k += 1
    return out


def stance_after(steps: dict[int, Step], index: int, start: Feet) -> Feet:
    """Both feet once step ``index`` is done (the other foot from the latest earlier step of that leg)."""
    pivot = steps[index].foot
    other = None
    for i in range(index - 1, min(steps) - 1, -1):
        if i in steps and steps[i].foot.leg != pivot.leg:
            other = steps[i].foot
            break
    if other is None:
        other = start[other_leg(pivot.leg)]
    return Feet(pivot, other) if pivot.leg == "left" else Feet(other, pivot)


def accepted_targets(link: NavigationLink, cfg: NavigationSettings, stance: Feet,
                     final: Pose) -> list[tuple[Pose, bool]]:
    """One candidate per stretch of accepted stances on the line to the goal, farthest stretch first (its
    farthest stance, and whether it is the goal). A stretch ends where the goal check refuses a stance (an
    obstacle, unmapped ground): when the planner finds a stance cut off, the stances right behind it are
    too, and the next stretch nearer is the one to try."""
    cands = candidates(stance.center(), final, cfg.spacing, cfg.min_advance)
    verdicts = link.check_goals(stance, cands, cfg.mode)
    out: list[tuple[Pose, bool]] = []
    prev_ok = False
    for i, (ok, _why) in enumerate(verdicts):
        if ok and not prev_ok:
            out.append((cands[i], i == 0))
        prev_ok = ok
    return out


def end_pose(plan: StepPlan) -> Pose:
    """The feet centre after the plan's last two steps, with the last step's yaw."""
    a, b = plan.steps[-1].foot.pose, plan.steps[-2].foot.pose if len(plan.steps) > 1 else plan.steps[-1].foot.pose
    return Pose.from_xyz_rpy(0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.0, yaw=a.yaw)
