"""What the planner shows in Rerun: the plan as foot boxes colored by risk, start/goal, each step's swing path
(``world/plan/swings``), expansions, timings, the latest body path (``world/plan/body_path``), and each step's
supported sole polygon (``world/plan/support``).

Foot boxes take the foot size of the parameter set the plan was made with. Each step of
``world/plan/steps`` carries its index, cost, risk, support, valid and colliding as per-instance AnyValues,
so selecting a box shows them. Expansions are drawn at the terrain height under them. Logs are on the shared
``time`` timeline and on ``plan`` (one number per planning request).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from common.model.messages import Feet, StepPlan
from common.runtime.rerun_log import stamp

DEFAULT_FOOT_SIZE = (0.26, 0.14)
SOLE_HALF_THICKNESS = 0.01
EXPANSION_LIFT = 0.01  # m above the terrain, so the points are not hidden in the surface
BODY_PATH_LIFT = 0.05  # m above the path's ground, so the line shows over the foot boxes
SUPPORT_LIFT = 0.002  # m above a foot box's top: the supported sole's outline
SWING_COLORS = {"left": [255, 120, 200], "right": [120, 220, 255]}


def risk_colors(risk: np.ndarray) -> np.ndarray:
    """Green (0) to red (1) per risk value."""
    r = np.clip(np.asarray(risk, dtype=float), 0.0, 1.0)
    return np.stack([255 * r, 255 * (1 - r), np.full_like(r, 40)], axis=-1).astype(np.uint8)


def foot_half_size(params: Any | None) -> tuple[float, float, float]:
    """Half extents of a foot box from a parameter set's ``foot/size`` (the Atlas size without one)."""
    x, y = DEFAULT_FOOT_SIZE
    if params is not None:
        x, y = params.get_float("foot/size/x", x), params.get_float("foot/size/y", y)
    return 0.5 * x, 0.5 * y, SOLE_HALF_THICKNESS


def support_outlines(steps: list[Any]) -> list[np.ndarray]:
    """Per step with a support polygon, its closed outline in the world, just above the foot box's top."""
    from common.model import geometry as geo
    out = []
    for s in steps:
        if len(s.support_polygon) < 3:
            continue
        poly = np.asarray(s.support_polygon + s.support_polygon[:1], np.float64)
        local = np.column_stack([poly, np.full(len(poly), SOLE_HALF_THICKNESS + SUPPORT_LIFT)])
        out.append(local @ geo.rot_matrix_from_quat(s.foot.pose.orientation).T + s.foot.pose.position)
    return out


def expansion_points(recent: Any, terrain: Any | None) -> np.ndarray:
    """(K, 3) float32 positions of expanded states: x, y and the terrain height there (0 where unknown)."""
    xy = np.asarray(recent, dtype=np.float64)[:, :2]
    z = np.zeros(len(xy))
    if terrain is not None and len(xy):
        z = np.nan_to_num(np.asarray(terrain.heights_at(xy), np.float64), nan=0.0)
    return np.column_stack([xy, z + EXPANSION_LIFT]).astype(np.float32)


class PlannerView:
    """Logs planner state to a RecordingStream; every method is a no-op without one."""

    def __init__(self, rec: Any | None):
        self.rec = rec
        self._plans = 0
        self._request: str | None = None
        self.half = foot_half_size(None)

    def _sequence(self, request_id: str | None) -> int:
        if request_id is None or request_id != self._request:
            self._plans += 1
            self._request = request_id
        return self._plans

    def _boxes(self, path: str, feet: list[Any], colors: Any, labels: list[str] | None = None,
               values: dict[str, Any] | None = None) -> None:
        import rerun as rr
        if not feet:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        centers = [f.pose.position for f in feet]
        quats = [rr.Quaternion(xyzw=f.pose.orientation) for f in feet]
        boxes = rr.Boxes3D(centers=centers, half_sizes=[self.half] * len(feet), quaternions=quats, colors=colors,
                           labels=labels, fill_mode="solid")
        if values:
            self.rec.log(path, boxes, rr.AnyValues(**values))
        else:
            self.rec.log(path, boxes)

    def plan(self, plan: StepPlan, stats: dict[str, Any], params: Any | None = None) -> None:
        """A finished plan: its steps (with their values), start, goal and path, and the planner's timings."""
        if self.rec is None:
            return
        import rerun as rr
        if params is not None:
            self.half = foot_half_size(params)
        stamp(self.rec, plan=self._sequence(plan.id or None))
        steps = plan.steps
        feet = [s.foot for s in steps]
        values = {"index": [int(s.index) for s in steps], "cost": [float(s.cost) for s in steps],
                  "risk": [float(s.risk) for s in steps], "support": [float(s.support) for s in steps],
                  "valid": [bool(s.valid) for s in steps], "colliding": [bool(s.colliding) for s in steps]}
        self._boxes("world/plan/steps", feet, risk_colors([s.risk for s in steps]),
                    [f"{s.index} {s.foot.leg[0].upper()}" for s in steps], values if steps else None)
        if plan.start is not None:
            self._boxes("world/plan/start", [plan.start.left, plan.start.right], [[80, 80, 255]] * 2)
        if plan.goal is not None:
            self._boxes("world/plan/goal", [plan.goal.left, plan.goal.right], [[255, 200, 0]] * 2)
        if feet:
            self.rec.log("world/plan/path", rr.LineStrips3D([[f.pose.position for f in feet]], radii=0.005))
        self._support(steps)
        self._swings(steps)
        for key in ("planning_time", "expansions", "time_to_first_solution"):
            if key in stats and stats[key] is not None:
                self.rec.log(f"metrics/planner/{key}", rr.Scalars(float(stats[key])))
        self.rec.log("metrics/planner/steps", rr.Scalars(float(len(steps))))
        self.rec.log("metrics/planner/cost", rr.Scalars(float(plan.cost)))

    def _support(self, steps: list[Any]) -> None:
        """``world/plan/support``: each step's supported sole polygon on its foot box, white where the whole sole
        has ground under it, orange where only part of it has."""
        import rerun as rr
        strips = support_outlines(steps)
        if not strips:
            self.rec.log("world/plan/support", rr.Clear(recursive=False))
            return
        drawn = [s for s in steps if len(s.support_polygon) >= 3]
        colors = [[235, 235, 235] if s.support >= 0.999 else [255, 140, 0] for s in drawn]
        self.rec.log("world/plan/support", rr.LineStrips3D(strips, radii=0.003, colors=colors),
                     rr.AnyValues(index=[int(s.index) for s in drawn], support=[float(s.support) for s in drawn]))

    def _swings(self, steps: list[Any]) -> None:
        """Each step's swing path as the sole centre's line, lift-off to touchdown, colored by leg and labelled
        with the step's index and apex."""
        import rerun as rr
        swung = [s for s in steps if len(s.swing_path) >= 2]
        if not swung:
            self.rec.log("world/plan/swings", rr.Clear(recursive=False))
            return
        self.rec.log("world/plan/swings", rr.LineStrips3D(
            [s.swing_path for s in swung], radii=0.004, colors=[SWING_COLORS[s.foot.leg] for s in swung],
            labels=[f"{s.index}: {100 * s.swing_height:.0f} cm" for s in swung]),
            rr.AnyValues(index=[int(s.index) for s in swung], swing_height=[float(s.swing_height) for s in swung]))

    def body_path(self, result: dict[str, Any]) -> None:
        """The latest body path (``planner/body_path``'s reply) as a line a little above the ground: blue when
        found, orange when it ends at the reached point nearest the goal (NO_PATH), labelled with why."""
        if self.rec is None:
            return
        import rerun as rr
        stamp(self.rec)
        pts = [[p["position"][0], p["position"][1], p["position"][2] + BODY_PATH_LIFT] for p in result.get("path", [])]
        if len(pts) < 2:
            self.rec.log("world/plan/body_path", rr.Clear(recursive=False))
            return
        found = result.get("status") == "FOUND"
        label = "body path" if found else f"NO_PATH {result.get('reason_code', '')}"
        self.rec.log("world/plan/body_path", rr.LineStrips3D([pts], radii=0.015, colors=[[60, 160, 255] if found
                                                                                          else [255, 140, 0]],
                                                             labels=[label]),
                     rr.AnyValues(length_m=float(result.get("length_m", 0.0)),
                                  known_fraction=float(result.get("known_fraction", 0.0)),
                                  reason=str(result.get("reason", ""))))
        self.rec.log("metrics/planner/body_path_ms", rr.Scalars(float(result.get("elapsed_ms", 0.0))))

    def progress(self, p: dict[str, Any], request_id: str | None = None, terrain: Any | None = None) -> None:
        """Search progress: the recently expanded states on the terrain, the expansion count."""
        if self.rec is None:
            return
        import rerun as rr
        stamp(self.rec, plan=self._sequence(request_id))
        recent = p.get("recent")
        if recent is not None and len(recent):
            self.rec.log("world/planner/expanded", rr.Points3D(expansion_points(recent, terrain), radii=0.01,
                                                               colors=[120, 120, 255]))
        if "expansions" in p:
            self.rec.log("metrics/planner/expansions_live", rr.Scalars(float(p["expansions"])))

    def text(self, msg: str) -> None:
        if self.rec is not None:
            import rerun as rr
            stamp(self.rec)
            self.rec.log("log/planner", rr.TextLog(msg))

    def feet(self, feet: Feet) -> None:
        if self.rec is not None:
            stamp(self.rec)
            self._boxes("world/plan/start", [feet.left, feet.right], [[80, 80, 255]] * 2)
