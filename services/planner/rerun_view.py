"""What the planner shows in Rerun: the plan as foot boxes colored by risk, start/goal, expansions, timings."""
from __future__ import annotations

from typing import Any

import numpy as np

from common.model.messages import Feet, StepPlan

FOOT_HALF = (0.13, 0.07, 0.01)


def risk_colors(risk: np.ndarray) -> np.ndarray:
    """Green (0) to red (1) per risk value."""
    r = np.clip(np.asarray(risk, dtype=float), 0.0, 1.0)
    return np.stack([255 * r, 255 * (1 - r), np.full_like(r, 40)], axis=-1).astype(np.uint8)


class PlannerView:
    """Logs planner state to a RecordingStream; every method is a no-op without one."""

    def __init__(self, rec: Any | None):
        self.rec = rec
        self._plans = 0

    def _boxes(self, path: str, feet: list[Any], colors: Any, labels: list[str] | None = None) -> None:
        import rerun as rr
        if not feet:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        centers = [f.pose.position for f in feet]
        quats = [rr.Quaternion(xyzw=f.pose.orientation) for f in feet]
        self.rec.log(path, rr.Boxes3D(centers=centers, half_sizes=[FOOT_HALF] * len(feet), quaternions=quats,
                                      colors=colors, labels=labels, fill_mode="solid"))

    def plan(self, plan: StepPlan, stats: dict[str, Any]) -> None:
        if self.rec is None:
            return
        import rerun as rr
        self._plans += 1
        self.rec.set_time("plan", sequence=self._plans)
        feet = [s.foot for s in plan.steps]
        self._boxes("world/plan/steps", feet, risk_colors([s.risk for s in plan.steps]),
                    [f"{s.index} {s.foot.leg[0].upper()}" for s in plan.steps])
        if plan.start is not None:
            self._boxes("world/plan/start", [plan.start.left, plan.start.right], [[80, 80, 255]] * 2)
        if plan.goal is not None:
            self._boxes("world/plan/goal", [plan.goal.left, plan.goal.right], [[255, 200, 0]] * 2)
        if feet:
            self.rec.log("world/plan/path", rr.LineStrips3D([[f.pose.position for f in feet]], radii=0.005))
        for key in ("planning_time", "expansions", "time_to_first_solution"):
            if key in stats and stats[key] is not None:
                self.rec.log(f"metrics/planner/{key}", rr.Scalars(float(stats[key])))
        self.rec.log("metrics/planner/steps", rr.Scalars(float(len(plan.steps))))

    def progress(self, p: dict[str, Any]) -> None:
        if self.rec is None:
            return
        import rerun as rr
        recent = p.get("recent")
        if recent is not None and len(recent):
            pts = np.asarray(recent, dtype=np.float32)[:, :2]
            z = np.zeros((len(pts), 1), np.float32)
            self.rec.log("world/planner/expanded", rr.Points3D(np.hstack([pts, z + 0.02]), radii=0.01,
                                                               colors=[120, 120, 255]))
        if "expansions" in p:
            self.rec.log("metrics/planner/expansions_live", rr.Scalars(float(p["expansions"])))

    def text(self, msg: str) -> None:
        if self.rec is not None:
            import rerun as rr
            self.rec.log("log/planner", rr.TextLog(msg))

    def feet(self, feet: Feet) -> None:
        if self.rec is not None:
            self._boxes("world/plan/start", [feet.left, feet.right], [[80, 80, 255]] * 2)
