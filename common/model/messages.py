"""The data model: feet, steps, step plans and plan requests/results, as plain data classes.

Every class converts to and from plain dicts (``to_dict``/``from_dict``), the form that travels in
msgpack or JSON and that ``schemas/`` describes. Poses are position + quaternion [qx, qy, qz, qw].
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.errors import ErrorCode

LEGS = ("left", "right")


def other_leg(leg: str) -> str:
    """The leg that is not ``leg``."""
    return "right" if leg == "left" else "left"


def _finite(values: Iterable[float], what: str) -> list[float]:
    out = [float(v) for v in values]
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{what} must be finite numbers, got {out}")
    return out


@dataclass
class Pose:
    """A 6-DoF pose in the world frame."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=float).reshape(3)
        self.orientation = np.asarray(self.orientation, dtype=float).reshape(4)

    @classmethod
    def from_xyz_rpy(cls, x: float, y: float, z: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
                     yaw: float = 0.0) -> Pose:
        return cls(np.array([x, y, z]), geo.quat_from_rpy(roll, pitch, yaw))

    @property
    def x(self) -> float:
        return float(self.position[0])

    @property
    def y(self) -> float:
        return float(self.position[1])

    @property
    def z(self) -> float:
        return float(self.position[2])

    @property
    def rpy(self) -> np.ndarray:
        return geo.rpy_from_quat(self.orientation)

    @property
    def yaw(self) -> float:
        return float(geo.yaw_from_quat(self.orientation))

    def compose(self, other: Pose) -> Pose:
        """self * other: ``other`` given in this pose's frame, returned in the world frame."""
        p, q = geo.compose(self.position, self.orientation, other.position, other.orientation)
        return Pose(p, q)

    def inverse(self) -> Pose:
        p, q = geo.inverse(self.position, self.orientation)
        return Pose(p, q)

    def relative_to(self, frame: Pose) -> Pose:
        """This pose expressed in ``frame``."""
        return frame.inverse().compose(self)

    def to_dict(self) -> dict[str, Any]:
        return {"position": [float(v) for v in self.position],
                "orientation": [float(v) for v in self.orientation]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Pose:
        pos = _finite(d["position"], "position")
        q = _finite(d.get("orientation", [0.0, 0.0, 0.0, 1.0]), "orientation")
        if len(pos) != 3 or len(q) != 4:
            raise ValueError("a pose needs position [x, y, z] and orientation [qx, qy, qz, qw]")
        return cls(np.array(pos), geo.normalize_quat(q))

    def copy(self) -> Pose:
        return Pose(self.position.copy(), self.orientation.copy())


@dataclass
class Foot:
    """One foot: which leg and the pose of its sole centre."""

    leg: str
    pose: Pose

    def __post_init__(self) -> None:
        if self.leg not in LEGS:
            raise ValueError(f"leg must be 'left' or 'right', got {self.leg!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"leg": self.leg, "pose": self.pose.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Foot:
        return cls(d["leg"], Pose.from_dict(d["pose"]))

    def copy(self) -> Foot:
        return Foot(self.leg, self.pose.copy())


@dataclass
class Feet:
    """Both feet of a stance."""

    left: Foot
    right: Foot

    def __getitem__(self, leg: str) -> Foot:
        return self.left if leg == "left" else self.right

    @classmethod
    def from_pose(cls, pose: Pose, separation: float = 0.22) -> Feet:
        """Feet standing side by side about ``pose`` (the stance centre), as the original's feet pose generator."""
        yaw = pose.yaw
        off = np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * (separation / 2.0)
        return cls(Foot("left", Pose(pose.position + off, pose.orientation.copy())),
                   Foot("right", Pose(pose.position - off, pose.orientation.copy())))

    def center(self) -> Pose:
        """Midpoint of the feet with the mean yaw (wrap-safe)."""
        p = 0.5 * (self.left.pose.position + self.right.pose.position)
        yl, yr = self.left.pose.yaw, self.right.pose.yaw
        yaw = yr + 0.5 * float(geo.wrap_angle(yl - yr))
        return Pose(p, geo.quat_from_yaw(yaw))

    def to_dict(self) -> dict[str, Any]:
        return {"left": self.left.to_dict(), "right": self.right.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Feet:
        left, right = Foot.from_dict(d["left"]), Foot.from_dict(d["right"])
        if left.leg != "left" or right.leg != "right":
            raise ValueError("feet.left must be the left leg and feet.right the right leg")
        return cls(left, right)

    def copy(self) -> Feet:
        return Feet(self.left.copy(), self.right.copy())


@dataclass
class Step:
    """One footstep of a plan: the foot that moves and where it lands, with its execution and quality data."""

    index: int
    foot: Foot
    swing_height: float = 0.10
    step_duration: float = 0.63
    cost: float = 0.0
    risk: float = 0.0
    valid: bool = True
    colliding: bool = False
    locked: bool = False
    modified: bool = False
    support: float = 1.0
    data: dict[str, Any] = field(default_factory=dict)
    swing_duration: float | None = None
    transfer_duration: float | None = None
    start_time: float = 0.0
    swing_path: list[list[float]] = field(default_factory=list)
    support_polygon: list[list[float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        # step_duration is the whole step (swing, then the double support that follows it); a producer that
        # gives only step_duration means all of it is swing.
        if self.transfer_duration is None:
            self.transfer_duration = 0.0 if self.swing_duration is None else max(
                0.0, float(self.step_duration) - float(self.swing_duration))
        if self.swing_duration is None:
            self.swing_duration = max(0.0, float(self.step_duration) - float(self.transfer_duration))

    def to_dict(self) -> dict[str, Any]:
        d = {"index": int(self.index), "foot": self.foot.to_dict(), "swing_height": float(self.swing_height),
             "step_duration": float(self.step_duration), "cost": float(self.cost), "risk": float(self.risk),
             "valid": bool(self.valid), "colliding": bool(self.colliding), "locked": bool(self.locked),
             "modified": bool(self.modified), "support": float(self.support), "data": dict(self.data),
             "swing_duration": float(self.swing_duration), "transfer_duration": float(self.transfer_duration),
             "start_time": float(self.start_time)}
        if self.swing_path:
            d["swing_path"] = [[float(v) for v in p] for p in self.swing_path]
        if self.support_polygon:
            d["support_polygon"] = [[float(v) for v in p] for p in self.support_polygon]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Step:
        return cls(index=int(d["index"]), foot=Foot.from_dict(d["foot"]),
                   swing_height=float(d.get("swing_height", 0.10)), step_duration=float(d.get("step_duration", 0.63)),
                   cost=float(d.get("cost", 0.0)), risk=float(d.get("risk", 0.0)), valid=bool(d.get("valid", True)),
                   colliding=bool(d.get("colliding", False)), locked=bool(d.get("locked", False)),
                   modified=bool(d.get("modified", False)), support=float(d.get("support", 1.0)),
                   data=dict(d.get("data", {})),
                   swing_duration=None if d.get("swing_duration") is None else float(d["swing_duration"]),
                   transfer_duration=None if d.get("transfer_duration") is None else float(d["transfer_duration"]),
                   start_time=float(d.get("start_time", 0.0)),
                   swing_path=[[float(v) for v in p] for p in d.get("swing_path", [])],
                   support_polygon=[[float(v) for v in p] for p in d.get("support_polygon", [])])

    def copy(self) -> Step:
        s = Step.from_dict(self.to_dict())
        return s


@dataclass
class StepPlan:
    """A sequence of steps from a start stance to a goal stance, with the versions it was made with."""

    id: str = ""
    start: Feet | None = None
    goal: Feet | None = None
    steps: list[Step] = field(default_factory=list)
    cost: float = 0.0
    parameter_set: str = ""
    parameter_revision: int = 0
    terrain_version: int = -1
    final_epsilon: float = float("nan")
    planning_time: float = 0.0
    data: dict[str, Any] = field(default_factory=dict)
    total_duration: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"id": self.id, "steps": [s.to_dict() for s in self.steps], "cost": float(self.cost),
                             "total_duration": float(self.total_duration),
                             "parameter_set": self.parameter_set, "parameter_revision": int(self.parameter_revision),
                             "terrain_version": int(self.terrain_version),
                             "final_epsilon": None if math.isnan(self.final_epsilon) else float(self.final_epsilon),
                             "planning_time": float(self.planning_time), "data": dict(self.data)}
        if self.start is not None:
            d["start"] = self.start.to_dict()
        if self.goal is not None:
            d["goal"] = self.goal.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StepPlan:
        eps = d.get("final_epsilon")
        return cls(id=str(d.get("id", "")),
                   start=Feet.from_dict(d["start"]) if d.get("start") else None,
                   goal=Feet.from_dict(d["goal"]) if d.get("goal") else None,
                   steps=[Step.from_dict(s) for s in d.get("steps", [])], cost=float(d.get("cost", 0.0)),
                   parameter_set=str(d.get("parameter_set", "")),
                   parameter_revision=int(d.get("parameter_revision", 0)),
                   terrain_version=int(d.get("terrain_version", -1)),
                   final_epsilon=float("nan") if eps is None else float(eps),
                   planning_time=float(d.get("planning_time", 0.0)), data=dict(d.get("data", {})),
                   total_duration=float(d.get("total_duration", 0.0)))

    def step(self, index: int) -> Step | None:
        """The step with the given index, or None."""
        for s in self.steps:
            if s.index == index:
                return s
        return None

    def is_consistent(self) -> tuple[bool, str]:
        """Indices consecutive and legs alternating (what the original's isConsistent checked)."""
        for a, b in zip(self.steps, self.steps[1:]):
            if b.index != a.index + 1:
                return False, f"step indices jump from {a.index} to {b.index}"
            if a.foot.leg == b.foot.leg:
                return False, f"steps {a.index} and {b.index} move the same leg ({a.foot.leg})"
        return True, ""


@dataclass
class StepPlanRequest:
    """A planning request: start (or the robot's current feet), goal feet or pose, and budgets."""

    goal: Feet | Pose
    start: Feet | None = None
    id: str = ""
    start_foot: str = "auto"
    parameter_set: str = ""
    mode: str = "3d"
    max_planning_time: float = 2.0
    max_expansions: int = 0
    max_steps: int = 0
    first_solution_only: bool = False
    goal_tolerance: dict[str, float] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)
    waypoints: list[Pose] = field(default_factory=list)
    body_path: list[Pose] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"id": self.id, "goal": self.goal.to_dict(), "start_foot": self.start_foot,
                             "mode": self.mode, "max_planning_time": float(self.max_planning_time),
                             "max_expansions": int(self.max_expansions), "max_steps": int(self.max_steps),
                             "first_solution_only": bool(self.first_solution_only)}
        if self.start is not None:
            d["start"] = self.start.to_dict()
        if self.parameter_set:
            d["parameter_set"] = self.parameter_set
        if self.goal_tolerance:
            d["goal_tolerance"] = dict(self.goal_tolerance)
        if self.data:
            d["data"] = dict(self.data)
        if self.waypoints:
            d["waypoints"] = [p.to_dict() for p in self.waypoints]
        if self.body_path:
            d["body_path"] = [p.to_dict() for p in self.body_path]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StepPlanRequest:
        g = d["goal"]
        goal: Feet | Pose = Feet.from_dict(g) if "left" in g else Pose.from_dict(g)
        return cls(goal=goal, start=Feet.from_dict(d["start"]) if d.get("start") else None,
                   id=str(d.get("id", "")), start_foot=str(d.get("start_foot", "auto")),
                   parameter_set=str(d.get("parameter_set", "")), mode=str(d.get("mode", "3d")),
                   max_planning_time=float(d.get("max_planning_time", 2.0)),
                   max_expansions=int(d.get("max_expansions", 0)), max_steps=int(d.get("max_steps", 0)),
                   first_solution_only=bool(d.get("first_solution_only", False)),
                   goal_tolerance=dict(d.get("goal_tolerance", {})), data=dict(d.get("data", {})),
                   waypoints=[Pose.from_dict(p) for p in d.get("waypoints") or []],
                   body_path=[Pose.from_dict(p) for p in d.get("body_path") or []])


@dataclass
class StepPlanResult:
    """The answer to a StepPlanRequest: a plan (possibly partial) or an error code, plus statistics."""

    plan: StepPlan | None = None
    status: ErrorCode | None = None
    message: str = ""
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"ok": self.ok, "stats": dict(self.stats)}
        if self.plan is not None:
            d["plan"] = self.plan.to_dict()
        if self.status is not None:
            d["status"] = self.status.value
            d["message"] = self.message
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StepPlanResult:
        st = d.get("status")
        return cls(plan=StepPlan.from_dict(d["plan"]) if d.get("plan") else None,
                   status=ErrorCode(st) if st else None, message=str(d.get("message", "")),
                   stats=dict(d.get("stats", {})))
