"""Start and goal feet from a pose, and which foot takes the first step."""
from __future__ import annotations

import math

from common.model.messages import Feet, Pose

MOVE_THRESHOLD = 0.05


def feet_from_pose(pose: Pose, separation: float) -> Feet:
    """Feet side by side about a stance-centre pose (yaw only; z from the pose, re-aligned by the planner in 3D)."""
    flat = Pose.from_xyz_rpy(pose.x, pose.y, pose.z, 0.0, 0.0, pose.yaw)
    return Feet.from_pose(flat, separation)


def first_moving_foot(start: Feet, goal: Feet, requested: str = "auto") -> str:
    """The leg that takes the first step: ``requested`` unless 'auto'; then the foot on the side of the goal
    (goal left of the start stance: left foot first), else the side the goal turns to, else the left foot."""
    if requested in ("left", "right"):
        return requested
    c, g = start.center(), goal.center()
    rel = g.relative_to(c)
    if abs(rel.y) > MOVE_THRESHOLD:
        return "left" if rel.y > 0 else "right"
    dyaw = math.remainder(g.yaw - c.yaw, 2 * math.pi)
    if abs(dyaw) > MOVE_THRESHOLD:
        return "left" if dyaw > 0 else "right"
    return "left"
