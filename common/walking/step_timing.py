"""How long each step takes: its swing from the length of the swing foot's path at the robot's foot speed, within
the robot's swing-time limits, then a transfer (double support); and when each step starts.

The one timing rule of the project: the planner times its plans with it, and re-times edited, re-aligned, stitched,
replanned and joined steps with it. Limits come from the parameter set (``step/min_swing_duration``,
``step/max_swing_duration``, ``step/max_foot_speed``, ``step/transfer_duration``), as IHMC scales its swing time
with step length between a minimum and a maximum.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.model.messages import Feet, Step, StepPlan

#: Where along the step a modelled swing reaches and leaves its apex (IHMC's default waypoint proportions).
APEX_PROPORTIONS = (0.15, 0.85)


@dataclass(frozen=True)
class TimingLimits:
    """A robot's step-timing limits: swing time bounds (s), top foot speed along the swing path (m/s) and the
    transfer (double support) time after each touchdown (s)."""

    min_swing: float = 0.40
    max_swing: float = 1.50
    max_foot_speed: float = 1.30
    transfer: float = 0.10

    @classmethod
    def from_params(cls, params: Any) -> TimingLimits:
        """The limits of a parameter set (the atlas defaults for keys it lacks)."""
        d = cls()
        lo = params.get_float("step/min_swing_duration", d.min_swing)
        return cls(min_swing=lo, max_swing=max(lo, params.get_float("step/max_swing_duration", d.max_swing)),
                   max_foot_speed=params.get_float("step/max_foot_speed", d.max_foot_speed),
                   transfer=params.get_float("step/transfer_duration", d.transfer))


def swing_length(p0: Sequence[float], p1: Sequence[float], swing_height: float,
                 path: Sequence[Sequence[float]] | None = None) -> float:
    """Metres the sole travels from ``p0`` (lift-off) to ``p1`` (touchdown): along ``path`` when one is given
    (the step's planned swing), else up to ``swing_height`` over the higher foothold at 15 % of the way, across,
    and down from 85 %."""
    if path is not None and len(path) >= 2:
        pts = np.asarray(path, np.float64)
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    x0, y0, z0 = (float(v) for v in p0[:3])
    x1, y1, z1 = (float(v) for v in p1[:3])
    d = math.hypot(x1 - x0, y1 - y0)
    apex = max(z0, z1) + max(0.0, float(swing_height))
    a, b = APEX_PROPORTIONS
    return math.hypot(a * d, apex - z0) + (b - a) * d + math.hypot((1.0 - b) * d, apex - z1)


def swing_duration(length: float, limits: TimingLimits) -> float:
    """Seconds of swing for a path of ``length`` m: at the top foot speed, clamped to the robot's swing limits."""
    t = length / limits.max_foot_speed if limits.max_foot_speed > 0 else limits.max_swing
    return float(min(max(t, limits.min_swing), limits.max_swing))


def time_step(step: Step, lift_off: Sequence[float], limits: TimingLimits) -> None:
    """Set the swing, transfer and step duration of ``step``, whose foot lifts off at ``lift_off`` (x, y, z)."""
    length = swing_length(lift_off, step.foot.pose.position, step.swing_height, step.swing_path)
    step.swing_duration = swing_duration(length, limits)
    step.transfer_duration = float(limits.transfer)
    step.step_duration = step.swing_duration + step.transfer_duration


def time_steps(steps: Sequence[Step], start: Feet | None, limits: TimingLimits,
               only: set[int] | None = None) -> None:
    """Time every step (or those whose index is in ``only``) from where its foot lifts off: the same leg's step
    before it, else its foot in ``start``; a step with neither keeps its durations."""
    last: dict[str, Any] = {}
    if start is not None:
        last = {"left": start.left.pose.position, "right": start.right.pose.position}
    for s in steps:
        p0 = last.get(s.foot.leg)
        if p0 is not None and (only is None or s.index in only):
            time_step(s, p0, limits)
        last[s.foot.leg] = s.foot.pose.position


def schedule(steps: Sequence[Step], t0: float = 0.0) -> float:
    """Set each step's start time, one after the other from ``t0``; returns the end of the last (t0 + the sum)."""
    t = float(t0)
    for s in steps:
        s.start_time = t
        t += float(s.step_duration)
    return t


def time_plan(plan: StepPlan, limits: TimingLimits | None) -> StepPlan:
    """Time every step of ``plan`` from its start feet (``limits`` None: keep the durations), set the start
    times and the plan's total duration; returns the plan."""
    if limits is not None:
        time_steps(plan.steps, plan.start, limits)
    plan.total_duration = schedule(plan.steps)
    return plan
