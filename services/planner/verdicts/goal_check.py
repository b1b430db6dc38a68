"""The planner's own goal check, for many candidate goals at once (``{ns}/planner/check_goal``).

Navigation asks it which stances on the way to a far goal the planner would accept as a goal now: the same
region, placement (support, intrusion, unknown) and collision checks a plan request runs before its search, on
the same map, so a goal it picks is never refused as INVALID_GOAL by the plan that follows.

Each refusal also says, in one machine-readable word, why (``REASONS``), and whether only a change of what is
already mapped can undo it (``final``), so a walk gives up on a goal nothing can reach instead of waiting for scans.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose
from services.planner.core.plugin_types import PlanningFailure, Robot
from services.planner.placement.feet_poses import feet_from_pose
from services.planner.placement.store import ContactLimits, place_feet, place_goal, to_foot
from services.planner.verdicts.enclosure import CutOff, cut_off

#: Most candidates one request may ask about.
MAX_GOALS = 256

#: Why a goal is refused (``reason_code``), and whether the reason is final: scans of unmapped ground cannot undo it.
REASONS = {
    "OFF_MAP": True,       # the goal lies outside the terrain map (not final when the map rolls with the robot)
    "TOO_FAR": False,      # the search region over start and goal is too large for one plan
    "UNMAPPED": False,     # the goal feet stand on ground not mapped (enough) yet
    "NO_FOOTHOLD": True,   # the mapped ground at the goal cannot carry a foot (support, intrusion, collision)
    "ENCLOSED": True,      # the goal's ground is closed in on every side
    "NO_PATH": False,      # not connected to the start (final when no unmapped ground could connect them)
}


@dataclass
class GoalVerdict:
    """Whether a plan to this goal would pass the planner's goal checks, and why not (a word and a sentence)."""

    ok: bool
    code: str = ""
    reason: str = ""
    reason_code: str = ""
    final: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "code": self.code, "reason": self.reason, "reason_code": self.reason_code,
                "final": self.final}


def _refused(reason_code: str, reason: str, code: ErrorCode = ErrorCode.INVALID_GOAL,
             final: bool | None = None) -> GoalVerdict:
    return GoalVerdict(False, code.value, reason, reason_code, REASONS[reason_code] if final is None else final)


def _final(reason_code: str, terrain: Any) -> bool:
    """Whether a refusal for ``reason_code`` is final on this map: off a rolling map is not (the map follows the
    robot, so the goal's ground comes into it as the robot walks)."""
    return REASONS[reason_code] and not (reason_code == "OFF_MAP" and bool(getattr(terrain, "rolling", False)))


def _off_map(terrain: Any, goal: Feet) -> bool:
    """Whether a goal foot lies outside the terrain map's extent."""
    if terrain is None:
        return False
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    return any(not (x0 <= f.pose.x < x1 and y0 <= f.pose.y < y1) for f in (goal.left, goal.right))


def _placement_reason(env: Any, terrain: Any, goal: Feet, limits: ContactLimits) -> str:
    """The reason word of a goal its placement or collision check refused: off the map, unmapped or no foothold.
    A sole whose support falls short only by ground not scanned yet is unmapped (unknown cells support nothing,
    but a scan may show them to), not without a foothold for good."""
    _, pl = place_feet(env.ctx, env.p.terrain, goal)
    if not pl.valid.all():
        return "OFF_MAP" if _off_map(terrain, goal) else "UNMAPPED"
    short = pl.support < limits.min_support
    unmapped = (pl.unknown > limits.max_unknown) | (short & (pl.support + pl.unknown >= limits.min_support))
    return "UNMAPPED" if unmapped.any() else "NO_FOOTHOLD"


def check_goals(planner: Any, terrain: Any, start: Feet, goals: list[Pose | Feet], mode: str = "3d",
                connected: bool = False, diagnose: bool = False) -> list[GoalVerdict]:
    """A verdict per goal, from the checks ``Planner.plan`` makes before it searches (with its loaded set).

    With ``connected``, the accepted goals are taken as stretches of consecutive ones, in the order given, and
    the first goal of each stretch also gets the plan's connectivity check (the heuristics' preparation: is the
    goal reachable over traversable, mapped ground?) until one passes; a stretch whose first goal is cut off is
    refused whole (NO_SOLUTION), since the goals right behind it are cut off by the same gap.

    A stretch refused so is NO_PATH, not final. With ``diagnose`` the first goal, once placed, is looked at for
    being cut off for good (``enclosure.cut_off``, about 0.1 s): refused as not connected, it learns whether it is
    ENCLOSED or cut off whatever the unmapped ground holds; accepted, only a final verdict refuses it (the
    connectivity check counts a start within half a metre of a wall or a cliff's edge as on both sides of it).
    For a walk deciding whether to give up."""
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
            word = "OFF_MAP" if _off_map(terrain if mode == "3d" else None, f) else "TOO_FAR"
            out[i] = _refused(word, why, final=_final(word, terrain))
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
            out[i] = GoalVerdict(True)
        else:
            word = _placement_reason(env, terrain, feet[i], limits) if mode == "3d" and terrain is not None \
                else "NO_FOOTHOLD"
            out[i] = _refused(word, why, final=_final(word, terrain))
    if connected:
        _check_connected(planner, terrain, start, placed_feet, out, mode)  # type: ignore[arg-type]
    first = out[0]
    if diagnose and first is not None and 0 in placed_feet and (first.ok or first.reason_code == "NO_PATH"):
        why = _cut_off(planner, terrain, start, placed_feet[0], mode)
        if why is not None and (why.final or not first.ok):
            out[0] = _refused(why.code, why.message if first.ok else f"{why.message} ({first.reason})",
                              ErrorCode.NO_SOLUTION, why.final)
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
        results = check_goals(planner, terrain, start, goals, mode, bool(req.get("connected")),
                              bool(req.get("diagnose")))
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
        first = feet[stretch[0]]
        try:
            planner.environment(start, first, terrain, mode, heuristics=True)
            return
        except PlanningFailure as e:
            if e.code != ErrorCode.NO_SOLUTION:
                return
            verdict = _refused("NO_PATH", e.message, ErrorCode.NO_SOLUTION)
            for i in stretch:
                out[i] = verdict


def _cut_off(planner: Any, terrain: Any, start: Feet, goal: Feet, mode: str) -> CutOff | None:
    """How the goal is cut off (enclosure.cut_off over the plan's search region), or None in 2D."""
    if terrain is None or mode != "3d":
        return None
    lattice, _ = planner.search_region(planner.params, start, goal, terrain, mode)
    x0, y0 = lattice.ix0 * lattice.cell, lattice.iy0 * lattice.cell
    bounds = (x0, x0 + lattice.width * lattice.cell, y0, y0 + lattice.height * lattice.cell)
    return cut_off(terrain, planner.params, bounds, start, goal)
