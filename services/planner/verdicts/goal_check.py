"""The planner's own goal check, for many candidate goals at once (``{ns}/planner/check_goal``).

Navigation asks it which stances on the way to a far goal the planner would accept as a goal now: the same
region, placement (support, intrusion, unknown) and collision checks a plan request runs before its search, on
the same map, so a goal it picks is never refused as INVALID_GOAL by the plan that follows.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose
from services.planner.core.plugin_types import PlanningFailure, Robot
from services.planner.placement.feet_poses import feet_from_pose
from services.planner.placement.store import ContactLimits, place_goal, to_foot

#: Most candidates one request may ask about.
MAX_GOALS = 256


@dataclass
class GoalVerdict:
    """Whether a plan to this goal would pass the planner's goal checks, and why not."""

    ok: bool
    code: str = ""
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "code": self.code, "reason": self.reason}


def check_goals(planner: Any, terrain: Any, start: Feet, goals: list[Pose | Feet], mode: str = "3d",
                connected: bool = False) -> list[GoalVerdict]:
    """A verdict per goal, from the checks ``Planner.plan`` makes before it searches (with its loaded set).

    With ``connected``, the accepted goals are taken as stretches of consecutive ones, in the order given, and
    the first goal of each stretch also gets the plan's connectivity check (the heuristics' preparation: is the
    goal reachable over traversable, mapped ground?) until one passes; a stretch whose first goal is cut off is
    refused whole (NO_SOLUTION), since the goals right behind it are cut off by the same gap."""
    params = planner.params
    if params is None:
        raise ValueError("no parameter set loaded")
    if len(goals) > MAX_GOALS:
        raise ValueError(f"at most {MAX_GOALS} goals per request, got {len(goals)}")
    sep = Robot.from_params(params).separation
    feet = [g if isinstance(g, Feet) else feet_from_pose(g, sep) for g in goals]
    out: list[GoalVerdict | None] = [None] * len(feet)
    candidates = []
    for i, f in enumerate(feet):
        _, why = planner.search_region(params, start, f, terrain, mode)
        if why:
            out[i] = GoalVerdict(False, ErrorCode.INVALID_GOAL.value, why)
        else:
            candidates.append(i)
    if not candidates:
        return out  # type: ignore[return-value]
    far = max(candidates, key=lambda i: (feet[i].center().x - start.center().x) ** 2
              + (feet[i].center().y - start.center().y) ** 2)
    env = planner.environment(start, feet[far], terrain, mode)
    limits = ContactLimits.from_params(params)
    placed_feet: dict[int, Feet] = {}
    for i in candidates:
        placed, why = place_goal(env.ctx, env.p.terrain, feet[i], limits, isinstance(goals[i], Feet))
        if why is None:
            why = planner._check_goal_collision(env, placed)
        if why is None:
            placed_feet[i] = Feet(to_foot(placed[0]), to_foot(placed[1]))
        out[i] = GoalVerdict(why is None, "" if why is None else ErrorCode.INVALID_GOAL.value, why or "")
    if connected:
        _check_connected(planner, terrain, start, placed_feet, out, mode)  # type: ignore[arg-type]
    return out  # type: ignore[return-value]


def check_goal_reply(req: dict[str, Any], planner: Any, terrain: Any, current_feet: Feet | None,
                     set_name: str) -> dict[str, Any]:
    """The reply to a ``planner/check_goal`` request: a verdict per goal, from the request's start feet or else
    the robot's current ones; a request the checks cannot run on is refused with the field at fault."""
    start = Feet.from_dict(req["start"]) if req.get("start") else current_feet
    if start is None:
        raise ServiceError(ErrorCode.INVALID_START, "no start feet: none given and no robot/feet received yet",
                           "/start")
    goals = [Feet.from_dict(g) if "left" in g else Pose.from_dict(g) for g in req["goals"]]
    mode = str(req.get("mode", "3d"))
    if terrain is None and mode == "3d":
        raise ServiceError(ErrorCode.INVALID_TERRAIN_MODEL, "the planner has no terrain map yet")
    try:
        results = check_goals(planner, terrain, start, goals, mode, bool(req.get("connected")))
    except ValueError as e:
        raise ServiceError(ErrorCode.INVALID_REQUEST, str(e), "/goals") from None
    return {"results": [r.to_dict() for r in results], "parameter_set": set_name,
            "terrain_version": int(getattr(terrain, "version", -1)) if terrain is not None else -1}


def _check_connected(planner: Any, terrain: Any, start: Feet, feet: dict[int, Feet], out: list[GoalVerdict],
                     mode: str) -> None:
    """``feet``: the accepted goals as placed on the terrain (the heuristics read the goal feet's height)."""
    stretches: list[list[int]] = []
    for i, v in enumerate(out):
        if v.ok:
            if stretches and stretches[-1][-1] == i - 1:
                stretches[-1].append(i)
            else:
                stretches.append([i])
    for stretch in stretches:
        try:
            planner.environment(start, feet[stretch[0]], terrain, mode, heuristics=True)
            return
        except PlanningFailure as e:
            if e.code != ErrorCode.NO_SOLUTION:
                return
            for i in stretch:
                out[i] = GoalVerdict(False, ErrorCode.NO_SOLUTION.value, e.message)
