"""What a step must pass before it goes to the controller, and the hold of the queue when it does not.

A step is sent only if the robot's actual stance can reach it: the stance foot is where the step before it
really landed (the planned pose while that step is still in flight), checked with the walk's reachability model
(``common.walking.reachability``, the planner's rule); and, once step control knows a terrain version, only if
the planner's own checks accept it on a version that was the newest one at most ``step_control/map_check_lag``
seconds ago (``map_checks``, ``map_versions``). A step that fails holds the queue at
it: nothing after it is sent, the robot stands, and the feedback's ``hold`` says which step and why until a
stitched plan replaces it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from common.model.messages import Step, other_leg

if TYPE_CHECKING:
    from services.step_control.walk_state import WalkState

#: Kinds of hold: the actual stance cannot reach the step; the current map rejects it; its check against the
#: newest map is not in yet.
LANDING, MAP, MAP_CHECK = "landing", "map", "map_check"


@dataclass
class Hold:
    """The queue holds before step ``index`` (``kind``, ``reason``) since ``since`` (wall clock)."""

    index: int
    kind: str
    reason: str
    since: float = field(default_factory=time.time)
    t0: float = field(default_factory=time.monotonic)

    def age(self) -> float:
        """Seconds the hold has lasted."""
        return time.monotonic() - self.t0

    def to_dict(self) -> dict[str, Any]:
        """The feedback's ``hold``."""
        return {"index": self.index, "kind": self.kind, "reason": self.reason, "since": self.since,
                "held_s": round(self.age(), 4)}


@dataclass
class HoldStats:
    """The holds of one walk: how many, the longest and their sum (s)."""

    count: int = 0
    max_s: float = 0.0
    total_s: float = 0.0

    def add(self, seconds: float) -> None:
        """Count a hold that lasted ``seconds``."""
        self.count += 1
        self.max_s = max(self.max_s, seconds)
        self.total_s += seconds

    def to_dict(self) -> dict[str, Any]:
        """The feedback's ``holds``."""
        return {"count": self.count, "max_s": round(self.max_s, 4), "total_s": round(self.total_s, 4)}


@dataclass(frozen=True)
class Verdict:
    """The planner's verdict on one queued step (``key``: the step as it was checked) at map ``version``."""

    version: int
    ok: bool
    reason: str
    key: dict[str, Any]

    def holds_for(self, step: Step, version: int) -> bool:
        """Whether this verdict is about ``step`` as it is queued now, on map ``version`` or a newer one."""
        return self.version >= version and self.key == step.to_dict()


def same_step(a: Step, b: Step) -> bool:
    """Whether two versions of a step ask the controller for the same thing."""
    return a.to_dict() == b.to_dict()


class StepGate:
    """The checks of one WalkState's steps before they are sent (the caller holds the walk's lock)."""

    def __init__(self, walk: WalkState):
        self.walk = walk

    def _pace(self, step: Step) -> float:
        """The controller's time for ``step`` over its planned duration, at most 1: a simulation that walks ten
        times faster gets a tenth of the map-check lag, so no more steps go on a replaced map's verdict than a
        robot walking in real time would send."""
        plugin = self.walk.plugin
        if plugin is None or step.step_duration <= 0:
            return 1.0
        return min(1.0, max(0.0, plugin.expected_duration(step) / float(step.step_duration)))

    def why_not(self, step: Step) -> tuple[str, str] | None:
        """(kind, reason) why ``step`` must not be sent now, or None."""
        walk = self.walk
        if walk.reach is not None:
            stance = walk.stance_before(step.index)[other_leg(step.foot.leg)]
            why = walk.reach.why_not(stance, step)
            if why is not None:
                landed = "where the step before it actually landed" if step.index - 1 <= walk.last_performed \
                    else "the stance"
                return LANDING, f"step {step.index} is not reachable from {landed}: {why}"
        if walk.terrain is not None and walk.params.map_check and walk.checks_available:
            version = walk.terrain[1]
            v = walk.verdicts.get(step.index)
            if v is not None and v.key != step.to_dict():
                v = None
            age = walk.verdict_age(v) if v is not None else 0.0
            if v is None or age > walk.params.map_check_lag * self._pace(step):
                walk.cv.notify_all()  # the map checks' thread takes it up at once
                had = f" (its verdict is on version {v.version})" if v is not None else ""
                error = f" ({walk.check_error})" if walk.check_error else ""
                return MAP_CHECK, f"step {step.index} waits for its check against map version {version}{had}{error}"
            if not v.ok:
                return MAP, f"map version {v.version} rejects step {step.index}: {v.reason}"
        return None
