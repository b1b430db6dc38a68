"""What the navigation loop needs and is told: the service calls (``NavigationLink``), its settings and a plan answer.

The Zenoh implementation of the link is ``common.walking.zenoh_link``; tests use an in-process one.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlan
from common.walking.reachability import ReachabilityModel

ENDED = ("FINISHED", "FAILED")
#: Errors a service restart causes and a retry cures.
RETRYABLE = (ErrorCode.TIMEOUT, ErrorCode.BUSY, ErrorCode.INVALID_TERRAIN_MODEL)


@dataclass
class NavigationSettings:
    """How the loop plans and replans (defaults suit the shipped robots and the simulated controller)."""

    goal_tolerance: float = 0.05      # m: the walk reached the goal when the feet centre is this close
    waypoint_tolerance: float = 0.1   # m: a waypoint is passed when the feet centre comes this close
    spacing: float = 0.1              # m between candidate goals on the line to the goal
    min_advance: float = 0.3          # m: a candidate nearer than this to the stance is no progress
    min_gain: float = 0.2             # m: a replan that gets no nearer than this to the goal than the plan is skipped
    first_budget: float = 2.0         # s: the first plan (the robot stands)
    max_budget: float = 1.0           # s: most a replan may take
    min_budget: float = 0.25          # s: least a replan gets (a new map version costs the planner ~0.1 s to prepare)
    margin: float = 0.15              # s: kept between a replan's deadline and the pivot step being sent
    standing_budget: float = 0.7      # s: a replan while the robot stands (its goal check and stitch: under 1 s)
    hold_budget: float = 0.5          # s: a replan for a step step control holds (the robot stands before it)
    max_wait: float = 30.0            # s: how long to stand waiting for the map before ending the walk short
    max_hold: float = 1.0             # s: longest stand before the queue's last step for a farther stance; then
                                      # the walk ends there (the next walk plans from standing)
    timeout: float = 900.0            # s: the whole navigation
    mode: str = "3d"
    max_walks: int = 4                # walks started (a walk that ended short is followed by a new one)
    body_path_distance: float | None = None  # m: farther goals are walked along a body path (None: the set's)
    body_path_first: float = 8.0      # m: goals farther than this try the body path's stances before the line's
    body_path_time: float = 0.2       # s: a body path query's search time (planner/body_path max_time)
    body_path_interval: float = 1.0   # s: least time between two body path queries while walking
    route_horizon: float = 8.0        # m along a body path: farthest candidate stance before its end
    route_offset: float = 0.3         # m: farthest a straight-line stance may lie off the body path


@dataclass
class PlanOutcome:
    """A plan answer: the plan (a partial one on TIMEOUT, when the planner found one) or the error."""

    plan: StepPlan | None
    code: str = ""
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    partial: bool = False
    round_trip_s: float = 0.0


@dataclass
class BodyPathAnswer:
    """A ``planner/body_path`` reply (``schemas/body_path_result.json``) and how long the question took."""

    status: str
    path: list[Pose]
    reason_code: str = ""
    reason: str = ""
    length_m: float = 0.0
    known_fraction: float = 0.0
    elapsed_ms: float = 0.0
    terrain_version: int = -1
    round_trip_s: float = 0.0

    @property
    def found(self) -> bool:
        return self.status == "FOUND"

    @classmethod
    def from_dict(cls, d: dict[str, Any], round_trip_s: float = 0.0) -> BodyPathAnswer:
        return cls(str(d["status"]), [Pose.from_dict(p) for p in d.get("path") or []], str(d.get("reason_code", "")),
                   str(d.get("reason", "")), float(d.get("length_m", 0.0)), float(d.get("known_fraction", 0.0)),
                   float(d.get("elapsed_ms", 0.0)), int(d.get("terrain_version", -1)), round_trip_s)


class NavigationLink(Protocol):
    """What the loop needs from the services (a Zenoh implementation, or an in-process one for tests)."""

    def feet(self) -> Feet: ...

    def feedback(self, timeout: float) -> dict[str, Any] | None:
        """The next step_control feedback (None when none came within ``timeout``)."""

    def map_version(self) -> int: ...

    def check_goals(self, start: Feet, goals: list[Pose], mode: str,
                    diagnose: bool = False) -> list[tuple[Any, ...]]:
        """A verdict per goal: (ok, reason), or (ok, reason, reason_code, final); ``diagnose`` asks whether a goal
        cut off is cut off for good (see planner/check_goal); a link that cannot tell ignores it."""

    def plan(self, start: Feet, goal: Pose, first_leg: str, budget: float, first_solution_only: bool,
             mode: str) -> PlanOutcome: ...

    def cancel_plans(self) -> None:
        """Cancel this link's plan requests still running or queued (a replan made useless by a hold)."""

    def reachability(self, plan: StepPlan) -> ReachabilityModel: ...

    def body_path(self, start: Feet, goal: Pose, waypoints: Sequence[Pose] = (),
                  max_time: float = 0.2) -> BodyPathAnswer:
        """The planner's body path from ``start`` through ``waypoints`` to ``goal`` (planner/body_path);
        ServiceError when there is no answer in time or the request is refused."""

    def body_path_distance(self) -> float:
        """Metres beyond which a goal is walked along a body path (the active set's ``body_path/min_distance``)."""

    def execute(self, plan: StepPlan, mode: str) -> dict[str, Any]: ...

    def command(self, command: str) -> dict[str, Any]: ...

    def report(self, progress: dict[str, Any]) -> None: ...


def error_outcome(e: ServiceError, t: float, result: dict[str, Any] | None = None) -> PlanOutcome:
    """A PlanOutcome for an error reply, keeping a partial plan the planner handed over with it."""
    plan = None
    partial = False
    if result and result.get("plan") and e.code in (ErrorCode.TIMEOUT, ErrorCode.CANCELLED):
        plan = StepPlan.from_dict(result["plan"])
        partial = True
        if len(plan.steps) < 1:
            plan = None
    return PlanOutcome(plan, e.code.value, e.message, (result or {}).get("stats", {}), partial, t)
