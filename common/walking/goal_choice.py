"""Where a plan or a replan heads: candidate stances on the line to the goal, the ones the planner's goal check
accepts, the stance a step sequence leaves the robot in, and when a goal is beyond reach (``unreachable``)."""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, Step, StepPlan, other_leg
from common.walking.body_route import arc_position, route_candidates, route_offset
from common.walking.navigation_link import NavigationLink, NavigationSettings, PlanOutcome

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


def accepted_targets(link: NavigationLink, cfg: NavigationSettings, stance: Feet, final: Pose,
                     route: Sequence[Pose] | None = None,
                     refusals: Counter[str] | None = None) -> list[tuple[Pose, bool]]:
    """One candidate per stretch of accepted stances on the line to the goal (along ``route``, a body path, when
    given), farthest stretch first (its farthest stance, and whether it is the goal). A stretch ends where the
    goal check refuses a stance (an obstacle, unmapped ground): when the planner finds a stance cut off, the
    stances right behind it are too, and the next stretch nearer is the one to try. ``refusals`` counts the goal
    check's reasons for the stances it refuses (``refusal_summary`` says them)."""
    if route:
        cands = route_candidates(route, stance.center(), final, cfg.spacing, cfg.min_advance, cfg.route_horizon)
    else:
        cands = candidates(stance.center(), final, cfg.spacing, cfg.min_advance)
    verdicts = link.check_goals(stance, cands, cfg.mode)
    out: list[tuple[Pose, bool]] = []
    prev_ok = False
    for i, verdict in enumerate(verdicts):
        ok = bool(verdict[0])
        if not ok and refusals is not None:
            refusals[str(verdict[1] if len(verdict) > 1 else "refused")[:100]] += 1
        if ok and not prev_ok:
            out.append((cands[i], i == 0))
        prev_ok = ok
    return out


def refusal_summary(refusals: Counter[str], most: int = 2) -> str:
    """How many candidate stances the goal check refused, and its commonest reasons."""
    total = sum(refusals.values())
    if not total:
        return "no stance was checked"
    top = "; ".join(f"{n} x {why}" for why, n in refusals.most_common(most))
    return f"{total} stances refused: {top}"


def gaining(found: list[tuple[Pose, bool]], goal: Pose, plan_goal: Pose | None, min_gain: float,
            route: Sequence[Pose] | None = None) -> list[tuple[Pose, bool]]:
    """The targets, farthest first, up to the first that gets no nearer the goal than the plan's own goal by
    ``min_gain`` (all without a plan goal): nearer in a straight line, or along ``route`` (a body path)."""
    if plan_goal is None:
        return list(found)
    out = []
    for target, final in found:
        if not final:
            if route:
                if arc_position(route, target) < arc_position(route, plan_goal) + min_gain:
                    break
            elif distance(target, goal) > distance(plan_goal, goal) - min_gain:
                break
        out.append((target, final))
    return out


def tries(link: NavigationLink, cfg: NavigationSettings, found: list[tuple[Pose, bool]], stance: Feet, goal: Pose,
          route: Sequence[Pose] | None, gain_from: Pose | None, body: Any = None,
          refusals: Counter[str] | None = None) -> Iterator[tuple[Pose, bool]]:
    """The targets a plan tries in turn: the straight line's (``found``), then, for a far goal whose straight line
    gives no plan, those along its body path (``route``; ``body``, its ``BodyRoute``, is then marked engaged).
    A goal farther than ``cfg.body_path_first`` tries the body path's first: on a long way the straight line
    leads into walls and dead ends that the map does not show yet. With a body path, a stance on the straight
    line counts only when it lies farther along the path (``along_route``): leaving a dead end, the line's stances
    lie back inside it, nearer the goal as the crow flies, and would turn the walk round."""
    c = stance.center()
    if route:
        found = along_route(found, route, c, gain_from, cfg)
    first = bool(route) and math.hypot(goal.x - c.x, goal.y - c.y) > cfg.body_path_first
    if not first:
        yield from found[:MAX_TARGETS]
    if route:
        if body is not None:
            body.engaged = True
        along = accepted_targets(link, cfg, stance, goal, route, refusals)
        yield from gaining(along, goal, gain_from, cfg.min_gain, route)[:MAX_TARGETS]
    if first:
        yield from found[:MAX_TARGETS]


def along_route(found: list[tuple[Pose, bool]], route: Sequence[Pose], origin: Pose, gain_from: Pose | None,
                cfg: NavigationSettings) -> list[tuple[Pose, bool]]:
    """The targets (the goal itself always) that lie at least ``min_advance`` farther along ``route`` than
    ``origin``, ``min_gain`` farther than ``gain_from`` (the plan's own goal) when given, and within
    ``route_offset`` of it: the body path keeps the body clear of walls, and a stance on the straight line far off
    it (cutting a corner) stands where the map has not shown the wall yet, so its plan is refused once it does."""
    least = arc_position(route, origin) + cfg.min_advance
    if gain_from is not None:
        least = max(least, arc_position(route, gain_from) + cfg.min_gain)
    return [(t, final) for t, final in found
            if final or (arc_position(route, t) >= least - 1e-9 and route_offset(route, t) <= cfg.route_offset)]


def end_pose(plan: StepPlan) -> Pose:
    """The feet centre after the plan's last two steps, with the last step's yaw."""
    a, b = plan.steps[-1].foot.pose, plan.steps[-2].foot.pose if len(plan.steps) > 1 else plan.steps[-1].foot.pose
    return Pose.from_xyz_rpy(0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.0, yaw=a.yaw)


@dataclass
class GoalStatus:
    """The goal check's verdict on the goal itself: accepted, or why not (a sentence, a word, and whether scans
    of unmapped ground could still change it)."""

    ok: bool
    reason: str = ""
    reason_code: str = ""
    final: bool = False

    @classmethod
    def of(cls, verdict: tuple[Any, ...]) -> GoalStatus:
        """From a link's verdict tuple: (ok, reason) or (ok, reason, reason_code, final)."""
        ok, reason = bool(verdict[0]), str(verdict[1]) if len(verdict) > 1 else ""
        code = str(verdict[2]) if len(verdict) > 2 else ""
        return cls(ok, reason, code, bool(verdict[3]) if len(verdict) > 3 else False)


def goal_status(link: NavigationLink, stance: Feet, goal: Pose, mode: str) -> GoalStatus:
    """The goal check's verdict on ``goal`` from ``stance``, diagnosed for being cut off for good (``diagnose``)."""
    verdicts = link.check_goals(stance, [goal], mode, diagnose=True)
    return GoalStatus.of(verdicts[0]) if verdicts else GoalStatus(False, "no answer from the goal check")


def unreachable(link: NavigationLink, cfg: NavigationSettings, stance: Feet, goal: Pose, standing_s: float,
                last_failure: str = "") -> GoalStatus | None:
    """Why a robot standing at ``stance``, with no farther stance it can plan to, should give the goal up now, or
    None to keep trying: at once when the goal check's reason is final (enclosed, off the map, no foothold, cut
    off whatever the unmapped ground holds); after one planning budget (``first_budget``) standing when the goal
    is not connected or every plan failed, since the map a standing robot sees no longer grows."""
    status = goal_status(link, stance, goal, cfg.mode)
    if not status.ok and status.final:
        return status
    if standing_s < cfg.first_budget:
        return None
    if not status.ok and status.reason_code == "NO_PATH":
        return status
    if last_failure:
        return GoalStatus(False, f"no plan found: {last_failure}", "NO_PATH", False)
    return None


def stance_invalid(out: PlanOutcome) -> GoalStatus | None:
    """Why the robot cannot walk on from the stance a plan started from, when the planner says that stance cannot
    be stood on (INVALID_START: a foot inside an obstacle or in the air on the current map), or None. Only a
    stance of feet that really landed there makes it final: the robot cannot step anywhere from it, so the walk
    ends at once saying so rather than retrying until a timeout."""
    if out.plan is not None or out.code != ErrorCode.INVALID_START.value:
        return None
    return GoalStatus(False, f"the robot stands where the map says it cannot: {out.message}",
                      ErrorCode.INVALID_START.value, True)
