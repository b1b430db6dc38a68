"""Operator interaction on finished plans: re-align, re-validate and re-cost a plan; move one step.

Both functions take a plan as the operator sees it and return a new plan plus a verdict per step; they
never raise for an invalid plan (that is the answer), only for a parameter set that does not load.
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Foot, Pose, StepPlan
from common.pluginlib.params import ParameterSet
from common.walking.reachability import ReachabilityModel
from common.walking.step_timing import TimingLimits, time_plan
from common.walking.stitching import stitch_plans
from services.planner.core.state import FootPose, StepBatch
from services.planner.placement.contact_areas import fill_support_polygons
from services.planner.placement.store import ContactLimits, foot_pose, to_foot
from services.planner.planner import Planner
from services.planner.search.environment import FootstepEnvironment

MODES = ("3d", "validity", "collision", "cost", "swing")


def _planner(params: ParameterSet, planner: Planner | None) -> Planner:
    if planner is not None and planner.params is not None and planner.params.name == params.name \
            and planner.params.revision == params.revision:
        return planner
    p = Planner()
    p.load(params)
    return p


def _replan_swings(env: FootstepEnvironment, plan: StepPlan, seq: list[FootPose], indices: Iterable[int]) -> None:
    """Plan the swings of ``plan.steps[j]`` for each j in ``indices`` again (their footholds or starts moved), with
    the set's swing planner (which marks a step it cannot clear invalid); without one they keep theirs."""
    js = [j for j in indices if 0 <= j < len(plan.steps)]
    if env.p.swing is not None and js:
        env.p.swing.plan_swings(env.ctx, StepPlan(steps=[plan.steps[j] for j in js]), [seq[j] for j in js])


def _sequence(plan: StepPlan) -> list[FootPose]:
    """Swing-before and stance feet in front of the steps: [start mover, start stander, step 0, step 1, ...]."""
    first = plan.steps[0].foot.leg if plan.steps else "left"
    start = plan.start
    stand = "right" if first == "left" else "left"
    return [foot_pose(start[first]), foot_pose(start[stand])] + [foot_pose(s.foot, s.support) for s in plan.steps]


def _footholds(seq: list[FootPose]) -> list[tuple[float, float]]:
    """(x, y) of every foot a check of ``seq`` reads: the start feet and each step (the swing starts among them)."""
    return [(f.x, f.y) for f in seq]


def _realign(env: FootstepEnvironment, fp: FootPose) -> tuple[FootPose, dict[str, float]]:
    pl = env.p.terrain.place(env.ctx, np.array([fp.x]), np.array([fp.y]), np.array([fp.yaw]), margin=0.0)
    info = {"support": float(pl.support[0]), "unknown": float(pl.unknown[0]), "intrusion": float(pl.intrusion[0]),
            "known": bool(pl.valid[0])}
    if not pl.valid[0]:
        return fp, info
    return FootPose(fp.leg, fp.x, fp.y, float(pl.z[0]), float(pl.roll[0]), float(pl.pitch[0]), fp.yaw,
                    float(pl.support[0])), info


def _check(env: FootstepEnvironment, before: FootPose, stance: FootPose, after: FootPose,
           info: dict[str, float] | None, modes: set[str]) -> tuple[bool, bool, str, StepBatch]:
    """(valid, colliding, why, evaluated batch) of one step."""
    one = lambda v: np.array([v], float)
    b = StepBatch.build(after.leg, stance, before, one(after.x), one(after.y), one(after.yaw), one(after.z),
                        one(after.roll), one(after.pitch), support=one(after.support),
                        unknown=one(info["unknown"]) if info else None,
                        intrusion=one(info["intrusion"]) if info else None)
    if after.leg == stance.leg:
        return False, False, "moves the same leg as the step before", b
    if info is not None and env.ctx.mode == "3d" and env.ctx.terrain is not None:
        limits = ContactLimits.from_params(env.ctx.params)
        if not info["known"]:
            return False, False, "the foot is over unknown terrain", b
        if info["support"] < limits.min_support:
            return False, False, f"ground contact {info['support']:.2f} below {limits.min_support:.2f}", b
        if info["intrusion"] > limits.max_intrusion:
            return False, True, f"terrain cuts {info['intrusion']:.3f} m into the sole", b
        if info["unknown"] > limits.max_unknown:
            return False, False, f"{info['unknown']:.0%} of the sole is over unknown terrain", b
    ctx = env.ctx
    if "validity" in modes:
        for plug in env.p.reachability:
            if not plug.reachable(ctx, b).all():
                return False, False, f"not reachable from the step before ({plug.name})", b
    if "validity" in modes or "collision" in modes:
        for plug in env.p.collisions:
            if not plug.recheck_free(ctx, b).all():
                return False, True, f"collides ({plug.name})", b
    ev = env.evaluate(b, recheck=True)
    if not len(ev):
        return False, False, "rejected by a post-process or cost estimator (too risky or too high a swing)", b
    return True, False, "", ev


def update_plan(plan: StepPlan, terrain: Any | None, params: ParameterSet, modes: Iterable[str] = ("3d", "validity", "cost"),
                planner: Planner | None = None, compact: bool = True) -> dict[str, Any]:
    """Re-align the steps to the terrain ('3d', with their support polygons), recheck reachability and collision
    ('validity'), recompute cost and risk ('cost') and swing heights ('swing'), and re-time the steps; returns
    {plan, valid, invalid_steps, messages, cost}. The plugins prepare over the steps' box (``compact``) or, as a
    plan would, over the search region round the plan's start and goal."""
    modes = set(modes)
    unknown = modes - set(MODES)
    if unknown:
        raise ValueError(f"unknown update modes {sorted(unknown)} (known: {', '.join(MODES)})")
    out = StepPlan.from_dict(plan.to_dict())
    if out.start is None:
        raise ValueError("the plan has no start feet")
    mode = str(out.data.get("mode", "3d"))
    pl = _planner(params, planner)
    goal = out.goal or out.start
    seq = _sequence(out)
    env = pl.environment(out.start, goal, terrain, mode, around=_footholds(seq) if compact else None)
    messages: dict[int, str] = {}
    ok, why = out.is_consistent()
    if not ok:
        messages[-1] = why
    for i, step in enumerate(out.steps):
        after = seq[i + 2]
        info = None
        if "3d" in modes or "validity" in modes:
            realigned, info = _realign(env, after)
            if "3d" in modes and mode == "3d" and terrain is not None:
                after = realigned
                seq[i + 2] = after
                step.foot = to_foot(after)
                step.support = info["support"]
        valid, colliding, reason, ev = _check(env, seq[i], seq[i + 1], after, info, modes)
        step.valid, step.colliding = valid, colliding
        if "cost" in modes and valid:
            step.cost, step.risk = float(ev.cost[0]), float(np.clip(ev.risk[0], 0.0, 1.0))
        if "swing" in modes and valid:
            step.swing_height = max(step.swing_height, float(ev.swing_height[0]))
        if not valid:
            messages[step.index] = reason
    if "swing" in modes or "3d" in modes:
        _replan_swings(env, out, seq, range(len(out.steps)))
        for step in out.steps:
            if not step.valid and step.index not in messages:
                messages[step.index] = "no swing within step/max_swing_height clears the terrain"
    if "3d" in modes and mode == "3d" and terrain is not None:
        fill_support_polygons(env.ctx, env.p.terrain, out.steps)
    if "cost" in modes:
        out.cost = float(sum(s.cost for s in out.steps))
    time_plan(out, TimingLimits.from_params(params))
    return {"plan": out, "valid": not messages, "invalid_steps": sorted(k for k in messages if k >= 0),
            "messages": {str(k): v for k, v in messages.items()}, "cost": out.cost}


def edit_step(plan: StepPlan, index: int, new_pose: Pose, terrain: Any | None, params: ParameterSet,
              planner: Planner | None = None, realign: bool = True, compact: bool = True) -> dict[str, Any]:
    """Move step ``index`` to ``new_pose`` (x, y, yaw; z/roll/pitch and support polygon re-aligned to the terrain in
    3D), re-time the plan and report whether the step and its neighbours are still valid: {plan, step, valid,
    neighbours: {index: valid}, messages}. ``compact`` as for ``update_plan``."""
    out = StepPlan.from_dict(plan.to_dict())
    pos = [i for i, s in enumerate(out.steps) if s.index == index]
    if not pos:
        raise ValueError(f"the plan has no step {index}")
    k = pos[0]
    step = out.steps[k]
    r, p, y = new_pose.rpy
    step.foot = Foot(step.foot.leg, Pose(new_pose.position.copy(), geo.quat_from_rpy(r, p, y)))
    step.modified = True
    mode = str(out.data.get("mode", "3d"))
    pl = _planner(params, planner)
    seq = _sequence(out)
    env = pl.environment(out.start, out.goal or out.start, terrain, mode, around=_footholds(seq) if compact else None)
    messages: dict[int, str] = {}
    verdict: dict[int, bool] = {}
    for j in (k, k + 1, k + 2):
        if j >= len(out.steps):
            continue
        after = seq[j + 2]
        realigned, info = _realign(env, after)
        if j == k and realign and mode == "3d" and terrain is not None:
            after = realigned
            seq[j + 2] = after
            out.steps[j].foot = to_foot(after)
            out.steps[j].support = info["support"]
            fill_support_polygons(env.ctx, env.p.terrain, [out.steps[j]])
        valid, colliding, reason, ev = _check(env, seq[j], seq[j + 1], after, info, {"validity", "cost"})
        s = out.steps[j]
        s.valid, s.colliding = valid, colliding
        if valid:
            s.cost, s.risk = float(ev.cost[0]), float(np.clip(ev.risk[0], 0.0, 1.0))
            s.swing_height = float(ev.swing_height[0]) or s.swing_height
        else:
            messages[s.index] = reason
        verdict[s.index] = valid
    _replan_swings(env, out, seq, (k, k + 2))
    out.cost = float(sum(s.cost for s in out.steps))
    time_plan(out, TimingLimits.from_params(params))
    return {"plan": out, "step": out.steps[k], "valid": verdict.get(index, False),
            "neighbours": {str(i): v for i, v in verdict.items() if i != index},
            "messages": {str(i): m for i, m in messages.items()}}


def edit_step_reply(req: dict[str, Any], terrain: Any, params: ParameterSet, planner: Planner | None) -> dict[str, Any]:
    """``planner/edit_step``: the request's plan with step ``index`` moved to ``pose``, re-aligned and re-checked."""
    plan = StepPlan.from_dict(req["plan"])
    if plan.start is None:
        raise ServiceError(ErrorCode.INVALID_REQUEST, "the plan has no start feet: a step is checked against the "
                                                      "feet before it", "/plan/start")
    return edit_step(plan, int(req["index"]), Pose.from_dict(req["pose"]), terrain, params, planner=planner)


def update_plan_reply(req: dict[str, Any], terrain: Any, params: ParameterSet,
                      planner: Planner | None) -> dict[str, Any]:
    """``planner/update_plan``: the request's plan re-checked in its ``modes`` on ``terrain``, with its version."""
    res = update_plan(StepPlan.from_dict(req["plan"]), terrain, params, req.get("modes", ["3d", "validity", "cost"]),
                      planner=planner)
    res["terrain_version"] = int(getattr(terrain, "version", -1)) if terrain is not None else -1
    return res


def stitch_reply(req: dict[str, Any], params: ParameterSet) -> dict[str, Any]:
    """``planner/stitch``: ``new_plan`` moved onto ``plan`` at ``pivot`` (default its first step), re-timed."""
    current, new = StepPlan.from_dict(req["plan"]), StepPlan.from_dict(req["new_plan"])
    pivot = int(req.get("pivot", new.steps[0].index if new.steps else 0))
    out = stitch_plans(current, new, pivot, ReachabilityModel.from_params(params), TimingLimits.from_params(params))
    return {"plan": out.to_dict()}
