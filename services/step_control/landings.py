"""Where each performed step was planned and where its foot actually landed, and how far apart the two are."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from common.model import geometry as geo
from common.model.messages import Foot

#: The ``landed_poses`` of the feedback: whether the feet step control keeps are measured or only planned.
REPORTED = "reported"
PLANNED_ONLY = "planned (the controller reports no landed pose)"
NOT_YET = "not known yet (no step performed)"


@dataclass(frozen=True)
class LandingTolerance:
    """How far a landing may be off its plan and still count as on plan (``step_control/landing_tolerance``)."""

    position: float = 0.04
    yaw: float = 0.10
    height: float = 0.04

    @classmethod
    def from_list(cls, values: list[float]) -> LandingTolerance:
        """``[position m, yaw rad, height m]``; ValueError for anything else."""
        if len(values) != 3 or not all(math.isfinite(v) and v >= 0 for v in values):
            raise ValueError(f"step_control/landing_tolerance must be [position m, yaw rad, height m] >= 0, "
                             f"got {values}")
        return cls(*values)


@dataclass(frozen=True)
class Landing:
    """One performed step: the planned foot, the actual one (the planned one when the controller reported none)
    and the error between them."""

    index: int
    planned: Foot
    actual: Foot
    reported: bool
    position_error: float
    yaw_error: float
    height_error: float
    off: bool

    @classmethod
    def of(cls, index: int, planned: Foot, actual: Foot | None, tolerance: LandingTolerance) -> Landing:
        """The landing of step ``index``; ``actual`` None: the controller reported no pose (no error by
        construction)."""
        landed = actual if actual is not None else planned
        d = landed.pose.position - planned.pose.position
        pos = math.hypot(float(d[0]), float(d[1]))
        yaw = float(geo.wrap_angle(landed.pose.yaw - planned.pose.yaw))
        height = float(d[2])
        off = pos > tolerance.position or abs(yaw) > tolerance.yaw or abs(height) > tolerance.height
        return cls(index, planned.copy(), landed.copy(), actual is not None, pos, yaw, height, off)

    def error(self) -> dict[str, float]:
        """Actual against planned: horizontal distance, yaw and height difference."""
        return {"position_m": self.position_error, "yaw_rad": self.yaw_error, "height_m": self.height_error}

    def to_dict(self) -> dict[str, Any]:
        """The feedback's and the journal's form."""
        return {"index": self.index, "leg": self.planned.leg, "planned": self.planned.pose.to_dict(),
                "actual": self.actual.pose.to_dict(), "reported": self.reported, "error": self.error(),
                "off": self.off}
