"""A walk's waypoints: which are done (the robot's feet came within a tolerance), which remain, which were missed
and why, and where the plans head meanwhile (the first waypoint no plan passes through yet, or the goal).

A plan that reaches a waypoint anchors it at its last step; the walk then goes on to the next one from that step
(replans pivot at or after it), so the robot walks through the waypoint without stopping. A replan that starts
before an anchor heads for that waypoint again.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from common.model.messages import Feet, Pose


def waypoint_poses(points: Sequence[Sequence[float | None]], goal: Pose) -> list[Pose]:
    """Poses for ``(x, y[, yaw])`` points: a yaw not given (absent or None) points to the next waypoint (the goal
    after the last)."""
    xy = [(float(p[0]), float(p[1])) for p in points]
    out = []
    for i, p in enumerate(points):
        yaw = p[2] if len(p) > 2 else None
        if yaw is None:
            nx, ny = xy[i + 1] if i + 1 < len(xy) else (goal.x, goal.y)
            dx, dy = nx - xy[i][0], ny - xy[i][1]
            yaw = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else goal.yaw
        out.append(Pose.from_xyz_rpy(xy[i][0], xy[i][1], 0.0, yaw=float(yaw)))
    return out


@dataclass
class Missed:
    """A waypoint given up: its index, the reason word (the goal check's, or NOT_REACHED) and a sentence."""

    index: int
    reason_code: str
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "reason_code": self.reason_code, "reason": self.reason}


@dataclass
class Waypoints:
    """The waypoints of one navigation, in order, and how far the walk and its plans got through them."""

    poses: list[Pose]
    tolerance: float = 0.1
    done: list[int] = field(default_factory=list)
    missed: list[Missed] = field(default_factory=list)
    anchors: dict[int, int] = field(default_factory=dict)  # waypoint -> the plan step whose stance reaches it

    @property
    def next(self) -> int:
        """The first waypoint neither done nor missed (``len(poses)`` when none remains)."""
        return len(self.done) + len(self.missed)

    def resolved(self) -> bool:
        return self.next >= len(self.poses)

    def remaining(self) -> list[int]:
        return list(range(self.next, len(self.poses)))

    def leg_for(self, pivot: int | None = None) -> int:
        """The waypoint a plan from step ``pivot`` heads for: the first remaining one that no plan step up to
        ``pivot`` reaches (None: the first without an anchor); ``len(poses)`` means the goal."""
        for i in range(self.next, len(self.poses)):
            a = self.anchors.get(i)
            if a is None or (pivot is not None and a > pivot):
                return i
        return len(self.poses)

    def target(self, goal: Pose, leg: int) -> Pose:
        return self.poses[leg] if leg < len(self.poses) else goal

    def min_pivot(self) -> int:
        """The first step a replan heading past the anchored waypoints may start from (-1: any)."""
        live = [a for i, a in self.anchors.items() if i >= self.next]
        return max(live) if live else -1

    def planned(self, leg: int, reached: bool, last_index: int) -> None:
        """A plan (or a stitched replan) heading for ``leg`` now ends at step ``last_index``; ``reached``: at it."""
        for i in [i for i in self.anchors if i >= leg or self.anchors[i] > last_index]:
            del self.anchors[i]
        if reached and leg < len(self.poses):
            self.anchors[leg] = last_index

    def new_walk(self) -> None:
        self.anchors.clear()

    def observe(self, stance: Feet, performed: int | None = None) -> list[int]:
        """Mark done the next waypoints the stance's centre is within ``tolerance`` of; a waypoint whose anchor
        step ``performed`` passed without coming that close is missed. The indices newly done."""
        out = []
        while not self.resolved():
            i = self.next
            d = math.hypot(stance.center().x - self.poses[i].x, stance.center().y - self.poses[i].y)
            if d <= self.tolerance:
                self.done.append(i)
                self.anchors.pop(i, None)
                out.append(i)
                continue
            a = self.anchors.get(i)
            if performed is not None and a is not None and performed >= a:
                self.miss("NOT_REACHED", f"the feet passed {d:.2f} m from it (tolerance {self.tolerance:g} m)")
                continue
            break
        return out

    def miss(self, reason_code: str, reason: str) -> int:
        """Give the next waypoint up, saying why; its index."""
        i = self.next
        self.missed.append(Missed(i, reason_code or "NO_PATH", reason))
        self.anchors.pop(i, None)
        return i

    def report(self) -> dict[str, Any]:
        """The contract's form: ``{done, remaining, missed: [{index, reason_code, reason}]}``."""
        return {"done": list(self.done), "remaining": self.remaining(), "missed": [m.to_dict() for m in self.missed]}
