"""The robot's route: body paths (``planner/body_path``) and footstep plans through a request's waypoints.

A body path is found by the parameter set's ``BodyPathPlanner`` plugin, on a private copy beside any running
plan. A plan request with waypoints is planned stretch by stretch (start to the first waypoint, waypoint to
waypoint, the last to the goal), each stretch starting from the feet the one before ended on with the other
foot, and the stretches joined into one plan whose steps alternate feet throughout.
"""
from __future__ import annotations

import copy
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest, StepPlanResult, other_leg
from common.pluginlib.config import parameter_sets, plugin_set
from common.pluginlib.params import ParameterSet
from common.walking.step_timing import time_plan
from services.planner.core.plugin_types import BodyPath, BodyPathPlanner

#: the least search time one stretch of a plan through waypoints gets
MIN_STRETCH_TIME = 0.05


def body_planner(planner: Any, params: ParameterSet) -> BodyPathPlanner:
    """A configured private body path planner of ``params``' plugin set (the loaded one's, copied, when it is
    the planner's set); INVALID_PARAMETERS when the set has none."""
    loaded = planner.manager.get_plugin(BodyPathPlanner) if params is planner.params else None
    if loaded is not None:
        plug = copy.copy(loaded)
    else:
        plug = None
        for desc in plugin_set(params.plugin_set, planner.db):
            cls = planner.db.resolve(desc.cls)
            if issubclass(cls, BodyPathPlanner):
                plug = cls(desc.name, desc.params)
                plug.initialize(params)
        if plug is None:
            raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"plugin set {params.plugin_set!r} of parameter set "
                                                             f"{params.name!r} has no body path planner",
                               "/parameter_set")
    plug.configure(params)
    return plug


def body_path_dict(path: BodyPath, rid: str, elapsed_s: float, terrain: Any, params: ParameterSet) -> dict[str, Any]:
    """The reply (and published result) of a body path query, as ``schemas/body_path_result.json``."""
    return {"id": rid, "status": path.status, "reason_code": path.reason_code, "reason": path.reason,
            "path": [p.to_dict() for p in path.poses], "length_m": round(path.length_m, 4),
            "known_fraction": round(path.known_fraction, 4), "elapsed_ms": round(elapsed_s * 1e3, 3),
            "terrain_version": int(getattr(terrain, "version", -1)) if terrain is not None else -1,
            "parameter_set": params.name, "expansions": int(path.expansions)}


def _pose(d: dict[str, Any], where: str) -> Pose:
    """A pose of the request; INVALID_REQUEST naming ``where`` when it has no unit quaternion or finite position."""
    try:
        p = Pose.from_dict(d)
    except ValueError as e:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"{where}: {e}", where) from None
    if not np.all(np.isfinite(p.position)):
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"{where}: the position must be finite", where)
    return p


def _start_pose(req: dict[str, Any], feet: Feet | None) -> Pose:
    given = req.get("start")
    if given is None:
        if feet is None:
            raise ServiceError(ErrorCode.INVALID_START, "no start: the request has none and the robot's feet "
                                                        "(robot/feet) are not known yet", "/start")
        return feet.center()
    if "left" in given:
        try:
            return Feet.from_dict(given).center()
        except ValueError as e:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"/start: {e}", "/start") from None
    return _pose(given, "/start")


def body_path_reply(req: dict[str, Any], planner: Any, terrain: Any, feet: Feet | None,
                    active: ParameterSet | None = None) -> dict[str, Any]:
    """Answer one ``planner/body_path`` request (already schema-checked) with its parameter set, else ``active``
    (default: the planner's loaded one); ServiceError on bad input."""
    t0 = time.monotonic()
    params = active if active is not None else planner.params
    name = req.get("parameter_set") or ""
    if name and (params is None or name != params.name):
        sets = parameter_sets()
        if name not in sets:
            raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"unknown parameter set {name!r}", "/parameter_set")
        params = sets[name]
    if params is None:
        raise ServiceError(ErrorCode.INVALID_PARAMETERS, "the planner has no parameter set loaded")
    start = _start_pose(req, feet)
    goal = _pose(req["goal"], "/goal")
    waypoints = [_pose(p, f"/waypoints/{i}") for i, p in enumerate(req.get("waypoints") or [])]
    max_time = float(req.get("max_time", 0.2))
    path = body_planner(planner, params).find(terrain, start, goal, waypoints, max_time)
    return body_path_dict(path, str(req.get("id") or ""), time.monotonic() - t0, terrain, params)


def path_between(path: list[Pose], start: Pose, goal: Pose) -> list[Pose]:
    """The part of a body path between the vertices nearest ``start`` and nearest ``goal`` (a plan to a sub-goal
    on a long path searches round that part only)."""
    if not path:
        return []
    xy = np.array([[p.x, p.y] for p in path])
    i = int(np.argmin(np.hypot(xy[:, 0] - start.x, xy[:, 1] - start.y)))
    j = int(np.argmin(np.hypot(xy[:, 0] - goal.x, xy[:, 1] - goal.y)))
    return path[min(i, j):max(i, j) + 1]


def _stretch_goals(request: StepPlanRequest) -> list[Pose | Feet]:
    return [*request.waypoints, request.goal]


def _budgets(request: StepPlanRequest, start: Feet, total: float) -> list[float]:
    """Each stretch's share of ``total`` seconds, by its straight length."""
    points = [start.center()] + [g if isinstance(g, Pose) else g.center() for g in _stretch_goals(request)]
    lengths = [max(math.hypot(b.x - a.x, b.y - a.y), 0.1) for a, b in zip(points, points[1:])]
    return [max(total * length / sum(lengths), MIN_STRETCH_TIME) for length in lengths]


def join(plans: list[StepPlan], request: StepPlanRequest) -> StepPlan:
    """One plan of consecutive stretches: their steps in order, re-indexed, from the first start to the last goal;
    ``data.waypoint_steps`` is the index of the step that reached each waypoint."""
    steps, reached = [], []
    for plan in plans:
        for s in plan.steps:
            s = copy.copy(s)
            s.index = len(steps)
            steps.append(s)
        reached.append(len(steps) - 1)
    last = plans[-1]
    out = StepPlan(id=request.id, start=plans[0].start, goal=last.goal, steps=steps,
                   cost=float(sum(p.cost for p in plans)), parameter_set=last.parameter_set,
                   parameter_revision=last.parameter_revision, terrain_version=last.terrain_version,
                   final_epsilon=max(p.final_epsilon for p in plans),
                   planning_time=float(sum(p.planning_time for p in plans)), data=dict(last.data))
    out.data["waypoint_steps"] = reached[:len(request.waypoints)]
    return time_plan(out, None)


def _relay(on_solution: Callable[[StepPlan, dict], None] | None, before: list[StepPlan],
           request: StepPlanRequest) -> Callable[[StepPlan, dict], None] | None:
    """A stretch's improved plans reported as the whole plan so far (the stretches before it, then it)."""
    if on_solution is None:
        return None
    return lambda plan, info: on_solution(join([*before, plan], request) if before else plan, info)


def plan_through(plan_one: Callable[..., StepPlanResult], request: StepPlanRequest, start: Feet,
                 default_time: float, cancel: threading.Event | None,
                 on_solution: Callable[[StepPlan, dict], None] | None) -> StepPlanResult:
    """Plan ``request`` through its waypoints: ``plan_one(stretch_request, start, on_solution)`` plans one stretch
    (the planner's own search); a stretch that fails fails the plan, with the stretches before it as a partial
    plan."""
    total = request.max_planning_time if request.max_planning_time > 0 else default_time
    budgets = _budgets(request, start, total)
    goals = _stretch_goals(request)
    done: list[StepPlan] = []
    stats: dict[str, Any] = {"expansions": 0, "planning_time": 0.0, "stretches": []}
    feet, first = start, request.start_foot
    for i, (goal, budget) in enumerate(zip(goals, budgets)):
        stretch = copy.copy(request)
        stretch.goal, stretch.start, stretch.start_foot = goal, feet, first
        stretch.waypoints, stretch.max_planning_time = [], budget
        res = plan_one(stretch, feet, _relay(on_solution, list(done), request))
        stats["expansions"] += int(res.stats.get("expansions", 0))
        stats["planning_time"] += float(res.stats.get("planning_time", 0.0))
        stats["stretches"].append(res.stats)
        where = f"waypoint {i}" if i < len(request.waypoints) else "the goal"
        if not res.ok or res.plan is None:
            partial = join(done, request) if done else None
            if partial is not None:
                partial.data["partial"] = True
            return StepPlanResult(plan=partial, status=res.status, stats=stats,
                                  message=f"the stretch to {where} failed: {res.message}")
        if res.plan.steps:
            done.append(res.plan)
            feet, first = end_feet(res.plan), other_leg(res.plan.steps[-1].foot.leg)
        elif i == len(goals) - 1 and not done:  # standing at the goal already
            done.append(res.plan)
        if cancel is not None and cancel.is_set() and i < len(goals) - 1:
            return StepPlanResult(plan=join(done, request) if done else None, status=ErrorCode.CANCELLED,
                                  stats=stats, message=f"planning was cancelled after the stretch to {where}")
    return StepPlanResult(plan=join(done, request), stats=_joined_stats(stats))


def _joined_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The whole plan's stats: the last stretch's, with the sums and the all-of flags over every stretch."""
    parts = stats["stretches"]
    out = {**parts[-1], **stats}
    for flag in ("proven_optimal", "optimal_in_search", "heuristic_admissible"):
        out[flag] = all(bool(p.get(flag)) for p in parts)
    first = parts[-1].get("time_to_first_solution")
    out["time_to_first_solution"] = None if first is None else \
        sum(float(p.get("planning_time", 0.0)) for p in parts[:-1]) + float(first)
    return out


def end_feet(plan: StepPlan) -> Feet:
    """Where the feet stand after the plan's last step: each foot's last step, else its start."""
    feet = plan.start.copy()
    for s in plan.steps:
        setattr(feet, s.foot.leg, copy.deepcopy(s.foot))
    return feet
