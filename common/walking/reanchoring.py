"""Re-anchoring a walk on what really happened: the actual landed feet laid over the planned steps, and the
feedback that calls for a replan now whatever the plan's goal (a held step, a step the newest map rejects, a
landing off its plan), with the pivot it starts from (DESIGN section 18).

A replan starts from the stance after its pivot step with the steps as they actually landed: the actual pose of
the last landed foot and the planned pose of the step in flight (IHMC's continuous walking plans from the stance
foot's sole and the swing foot's target).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.model.messages import Feet, Foot, Pose, Step, other_leg


def overlay_landings(steps: dict[int, Step], fb: dict[str, Any]) -> int:
    """Put the actual pose of every landing the feedback lists onto ``steps`` (in place); the number changed."""
    changed = 0
    for rec in fb.get("landings") or []:
        try:
            i = int(rec["index"])
            pose = Pose.from_dict(rec["actual"])
        except (KeyError, TypeError, ValueError):
            continue
        step = steps.get(i)
        if step is None or step.foot.leg != rec.get("leg", step.foot.leg):
            continue
        if step.foot.pose.to_dict() != pose.to_dict():
            step = step.copy()
            step.foot = Foot(step.foot.leg, pose)
            steps[i] = step
            changed += 1
    return changed


def pivot_step(steps: dict[int, Step], pivot: int, start: Feet) -> Step:
    """The walk's step ``pivot``; the one before the first step is the start foot of the other leg than it."""
    if pivot in steps:
        return steps[pivot].copy()
    first = steps[min(steps)]
    return Step(index=pivot, foot=start[other_leg(first.foot.leg)].copy())


@dataclass(frozen=True)
class Urgent:
    """A replan the feedback calls for now: from ``pivot`` (None: the first unsent step with time enough, before
    ``before``), ``why`` (for the user), and ``key`` (the same key is not replanned twice); ``fixed``: to the
    plan's own goal first (the map did not change, only where the robot stands)."""

    kind: str
    why: str
    key: tuple
    pivot: int | None = None
    before: int | None = None
    fixed: bool = False


def urgent_replan(fb: dict[str, Any], last_off: int) -> Urgent | None:
    """What in the feedback calls for a replan now: a hold at a step (from the step before it), a queued step the
    newest map rejects (before it is due), or a landing off its plan newer than ``last_off`` (from the first
    step with time enough)."""
    hold = fb.get("hold")
    if isinstance(hold, dict) and hold.get("kind") in ("landing", "map"):
        i = int(hold["index"])
        return Urgent("hold", f"step {i} is held: {hold.get('reason', '')}", ("hold", i, hold.get("since"),
                                                                            hold.get("reason")), pivot=i - 1,
                      fixed=hold.get("kind") == "landing")
    fc = int(fb.get("first_changeable", 0))
    bad = [b for b in fb.get("invalid_steps") or [] if int(b.get("index", -1)) >= fc]
    if bad:
        b = min(bad, key=lambda x: int(x["index"]))
        i = int(b["index"])
        return Urgent("map", f"the map of version {b.get('version')} rejects queued step {i}: {b.get('reason', '')}",
                      ("map", i, b.get("version")), before=i)
    off = [int(r["index"]) for r in fb.get("landings") or [] if r.get("off") and int(r["index"]) > last_off]
    if off:
        i = max(off)
        return Urgent("landing", f"step {i} landed off its plan", ("landing", i))
    return None
