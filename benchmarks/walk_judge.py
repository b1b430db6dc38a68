"""Judge a walk by where its feet landed, against the simulator's ground truth (not against the map).

A landing is a foot (the project's ``Foot``: leg and pose) the robot reported on ``robot/feet``. Its sole, a rigid
rectangle of the robot's foot size, is settled onto the true terrain (``World.height``) at its own tilt: it rests
on the highest ground beneath it. The landing is invalid when, on that true terrain:
- ground rises into the sole: it settles more than ``max_ground_clearance`` plus ``HEIGHT_SLACK`` above where
  the robot thought it would be (a box or a riser under it);
- too little of the sole bears on the ground (``foot_contact_support/minimal_support`` less ``SUPPORT_SLACK``;
  a foot half over an edge), or there is no ground under it at all;
- the ground under it is steeper than ``max_pitch`` / ``max_roll`` (plus ``SLOPE_SLACK``) in the foot's frame;
- it is higher or lower than the other foot by more than ``max_step_height`` (plus ``HEIGHT_SLACK``).
A landing is on an obstacle when its sole overlaps a late box that had appeared by then (``on_boxes``).
The slacks keep a map's few millimetres of error from counting as a fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.messages import Foot, Pose
from common.sim.worlds import Polytope, World, box, rectangle
from common.walking.reachability import ReachabilityModel

HEIGHT_SLACK = 0.01    # m
SUPPORT_SLACK = 0.10   # share of the sole
SLOPE_SLACK = 0.05     # rad
SOLE_SAMPLES = (13, 7)  # along and across the sole: 2 cm apart for a 0.26 x 0.14 m foot


@dataclass
class Limits:
    """What a landing must satisfy: the robot's foot and limits, read from its planner parameter set by the
    planner's own readers (``Robot``, ``ContactLimits``, ``ReachabilityModel``), so judge and planner agree."""

    foot: tuple[float, float]
    min_support: float
    clearance: float
    max_step_height: float
    max_roll: float
    max_pitch: float

    @classmethod
    def from_params(cls, p: Any) -> Limits:
        from services.planner.core.plugin_types import Robot
        from services.planner.placement.store import ContactLimits
        rule = ReachabilityModel.from_params(p)
        return cls(Robot.from_params(p).foot_size, ContactLimits.from_params(p).min_support,
                   p.get_float("foot_contact_support/max_ground_clearance", 0.02),
                   rule.max_dz, rule.max_roll, rule.max_pitch)


@dataclass
class Landing:
    """One foot put down: the foot as the robot reported it, and its place in the walk (1: the first landing)."""

    foot: Foot
    number: int = 1
    t: float = 0.0

    @classmethod
    def at(cls, leg: str, x: float, y: float, z: float, yaw: float, number: int = 1) -> Landing:
        """A level landing of ``leg`` at (x, y, z) facing ``yaw``."""
        return cls(Foot(leg, Pose.from_xyz_rpy(x, y, z, yaw=yaw)), number)

    @classmethod
    def from_foot(cls, foot: dict[str, Any], number: int = 1, t: float = 0.0) -> Landing:
        """From the project's Foot form ``{leg, pose: {position, orientation}}``."""
        return cls(Foot.from_dict(foot), number, t)


@dataclass
class Verdict:
    """What the true terrain says of one landing."""

    landing: Landing
    settled_z: float
    support: float
    faults: list[str] = field(default_factory=list)
    on_obstacle: bool = False


def _sole(land: Landing, foot: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World x, y of the sole's sample points and each point's height above the sole's centre at its tilt."""
    u = np.linspace(-foot[0] / 2, foot[0] / 2, SOLE_SAMPLES[0])
    v = np.linspace(-foot[1] / 2, foot[1] / 2, SOLE_SAMPLES[1])
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    pose = land.foot.pose
    roll, pitch, yaw = pose.rpy
    rise = -uu * math.sin(pitch) + vv * math.sin(roll)  # small-angle plane of the tilted sole
    dx, dy = geo.rotate_2d(uu, vv, yaw)
    return pose.x + dx, pose.y + dy, rise


def settle(world: World, land: Landing, limits: Limits) -> Verdict:
    """The landing's sole settled onto the true terrain, with the faults it has there (not the other foot's)."""
    x, y, rise = _sole(land, limits.foot)
    h = np.asarray(world.height(x, y), float)
    if not np.isfinite(h).any():
        return Verdict(land, float("nan"), 0.0, ["no ground under the sole"])
    h = np.where(np.isfinite(h), h, -np.inf)
    pose = land.foot.pose
    plane = pose.z + rise
    lift = float(np.max(h - plane))  # how far the sole must rise to rest on the highest ground beneath it
    gap = plane + lift - h
    support = float(np.mean(gap <= limits.clearance + HEIGHT_SLACK))
    out = Verdict(land, pose.z + lift, support)
    if lift > limits.clearance + HEIGHT_SLACK:
        out.faults.append(f"ground {lift:.3f} m into the sole")
    if support < limits.min_support - SUPPORT_SLACK:
        out.faults.append(f"support {support:.2f}")
    bear = gap <= limits.clearance + HEIGHT_SLACK
    if bear.sum() >= 3:
        du, dv = geo.rotate_2d(x - pose.x, y - pose.y, -pose.yaw)
        a = np.column_stack([du[bear], dv[bear], np.ones(int(bear.sum()))])
        coef, *_ = np.linalg.lstsq(a, h[bear], rcond=None)
        pitch, roll = abs(math.atan(coef[0])), abs(math.atan(coef[1]))
        if pitch > limits.max_pitch + SLOPE_SLACK:
            out.faults.append(f"pitch {pitch:.2f} rad")
        if roll > limits.max_roll + SLOPE_SLACK:
            out.faults.append(f"roll {roll:.2f} rad")
    return out


def _axes(corners: np.ndarray) -> list[np.ndarray]:
    edges = np.roll(corners, -1, axis=0) - corners
    return [np.array([-e[1], e[0]]) for e in edges[:2]]


def overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two rectangles (4 x 2 corners, in order) overlap with some area (separating axis test)."""
    for axis in _axes(a) + _axes(b):
        pa, pb = a @ axis, b @ axis
        if pa.max() <= pb.min() + 1e-9 or pb.max() <= pa.min() + 1e-9:
            return False
    return True


@dataclass
class Appearance:
    """A late box as the simulated sensor placed it, and how many landings it had counted when it appeared (the
    landings numbered higher found it there)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float
    after_landings: int

    @classmethod
    def from_event(cls, event: dict[str, Any]) -> Appearance:
        """From the sim sensor's ``sim-sensor: appeared {json}`` line (``LateObstacle.describe`` and ``steps``)."""
        return cls(tuple(event["center"]), tuple(event["size"]), float(event.get("yaw", 0.0)), int(event["steps"]))

    def part(self) -> Polytope:
        return box(self.center, self.size, (0.0, 0.0, self.yaw), name="late_box")

    def corners(self) -> np.ndarray:
        return rectangle(self.center[0], self.center[1], self.size[0], self.size[1], self.yaw)


def on_boxes(land: Landing, boxes: list[Appearance], foot: tuple[float, float]) -> bool:
    """Whether the sole overlaps one of the boxes seen from above."""
    pose = land.foot.pose
    sole = rectangle(pose.x, pose.y, foot[0], foot[1], pose.yaw)
    return any(overlaps(sole, b.corners()) for b in boxes)


def judge_walk(world: World, landings: list[Landing], appeared: list[Appearance], limits: Limits) -> dict[str, Any]:
    """Every landing judged on the true terrain as it was when it landed (``world`` with the late boxes there by
    then): the counts of invalid landings and of landings on a late box, and a line for each fault."""
    invalid, on_box, lines = 0, 0, []
    last: dict[str, float] = {}
    for land in landings:
        there = [a for a in appeared if land.number > a.after_landings]
        truth = World(world.parts + [a.part() for a in there], world.name, world.goal) if there else world
        v = settle(truth, land, limits)
        leg = land.foot.leg
        other = [z for side, z in last.items() if side != leg]
        if other and math.isfinite(v.settled_z) and abs(v.settled_z - other[0]) > limits.max_step_height + HEIGHT_SLACK:
            v.faults.append(f"{abs(v.settled_z - other[0]):.2f} m from the other foot's height")
        v.on_obstacle = on_boxes(land, there, limits.foot)
        if math.isfinite(v.settled_z):
            last[leg] = v.settled_z
        invalid += bool(v.faults)
        on_box += v.on_obstacle
        if v.faults or v.on_obstacle:
            lines.append(f"landing {land.number} ({leg} at {land.foot.pose.x:.2f}, {land.foot.pose.y:.2f}): "
                         + ", ".join(v.faults + (["on the late box"] if v.on_obstacle else [])))
    return {"landings": len(landings), "invalid": invalid, "on_obstacle": on_box, "faults": lines}
