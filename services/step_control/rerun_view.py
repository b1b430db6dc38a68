"""Rerun logging of execution: queued, executing and executed steps as foot boxes, the state, the queue size.

Entities: ``world/robot/steps/queued`` (the next ``MAX_QUEUED``), ``world/robot/steps/executing``,
``world/robot/steps/executed/b{n}`` (blocks of ``BLOCK`` steps, so a performed step re-logs one block, not the
whole trail; the last ``MAX_EXECUTED`` are kept), ``world/robot/feet``, ``log/step_control`` (text),
``metrics/step_control/queue_size`` and, per performed step, ``metrics/step_control/step`` (its cost, risk and
support as three series).
Every step box carries its index, cost, risk and support as per-instance AnyValues. Boxes are sized from the
active robot's ``foot/size`` (the planner role's parameter set). Logs are on the shared ``time`` timeline and,
for a step, on ``step``. Every call is a no-op without a recording.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable
from typing import Any

from common.model.messages import Feet, Foot, Step
from common.runtime.rerun_log import stamp
from services.planner.rerun_view import foot_half_size

BLOCK = 20
MAX_EXECUTED = 500
MAX_QUEUED = 100
STEP_SERIES = "metrics/step_control/step"
COLORS = {"queued": (120, 160, 255), "executing": (255, 200, 0), "executed": (80, 200, 80), "feet": (230, 230, 230)}


def step_values(steps: list[Step]) -> dict[str, list]:
    """Per-instance values shown in the selection panel for each step box."""
    return {"index": [int(s.index) for s in steps], "cost": [float(s.cost) for s in steps],
            "risk": [float(s.risk) for s in steps], "support": [float(s.support) for s in steps]}


class StepControlView:
    """Draws the step controller's progress into a RecordingStream (or nothing when it is None)."""

    def __init__(self, rec: Any | None):
        self.rec = rec
        self.half = foot_half_size(None)
        self._blocks: OrderedDict[int, list[Step]] = OrderedDict()
        self._last_index: int | None = None
        self._queued: dict[int, Step] = {}
        self._named = False
        self._queue_size: int | None = None
        self._lock = threading.Lock()

    def set_robot(self, params: Any) -> None:
        """Take the foot size of the active robot (a planner-role parameter set)."""
        self.half = foot_half_size(params)

    def _boxes(self, path: str, feet: Iterable[Foot], labels: list[str], color: tuple[int, int, int],
               steps: list[Step] | None = None) -> None:
        import rerun as rr

        feet = list(feet)
        if not feet:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        boxes = rr.Boxes3D(centers=[f.pose.position.tolist() for f in feet], half_sizes=[self.half] * len(feet),
                           quaternions=[rr.Quaternion(xyzw=f.pose.orientation.tolist()) for f in feet],
                           labels=labels, colors=[color] * len(feet))
        if steps:
            self.rec.log(path, boxes, rr.AnyValues(**step_values(steps)))
        else:
            self.rec.log(path, boxes)

    def queued(self, steps: list[Step]) -> None:
        """The queue after a new walk or an update."""
        if self.rec is None:
            return
        with self._lock:
            self._queued = {s.index: s for s in steps}
            stamp(self.rec)
            self._draw_queue()

    def _draw_queue(self) -> None:
        steps = [self._queued[i] for i in sorted(self._queued)[:MAX_QUEUED]]
        self._boxes("world/robot/steps/queued", [s.foot for s in steps], [str(s.index) for s in steps],
                    COLORS["queued"], steps)

    def executing(self, step: Step) -> None:
        if self.rec is None:
            return
        with self._lock:
            stamp(self.rec, step=step.index)
            self._queued.pop(step.index, None)
            self._draw_queue()
            self._boxes("world/robot/steps/executing", [step.foot], [str(step.index)], COLORS["executing"], [step])

    def performed(self, step: Step | None, feet: Feet) -> None:
        if self.rec is None:
            return
        import rerun as rr

        with self._lock:
            stamp(self.rec, step=step.index if step is not None else None)
            if step is not None:
                self._add_executed(step)
                if not self._named:
                    self.rec.log(STEP_SERIES, rr.SeriesLines(names=["cost", "risk", "support"]), static=True)
                    self._named = True
                self.rec.log(STEP_SERIES, rr.Scalars([float(step.cost), float(step.risk), float(step.support)]))
            self._boxes("world/robot/steps/executing", [], [], COLORS["executing"])
            self._boxes("world/robot/feet", [feet.left, feet.right], ["left", "right"], COLORS["feet"])

    def _add_executed(self, step: Step) -> None:
        """Append to the trail; an index not above the last one starts a new walk, so the old trail goes."""
        import rerun as rr

        if self._last_index is not None and step.index <= self._last_index:
            for old in self._blocks:
                self.rec.log(f"world/robot/steps/executed/b{old}", rr.Clear(recursive=False))
            self._blocks.clear()
        self._last_index = step.index
        n = step.index // BLOCK
        block = self._blocks.setdefault(n, [])
        block.append(step)
        while len(self._blocks) > MAX_EXECUTED // BLOCK:
            old, _ = self._blocks.popitem(last=False)
            self.rec.log(f"world/robot/steps/executed/b{old}", rr.Clear(recursive=False))
        self._boxes(f"world/robot/steps/executed/b{n}", [s.foot for s in block], [str(s.index) for s in block],
                    COLORS["executed"], block)

    def feedback(self, fb: Any) -> None:
        if self.rec is None:
            return
        import rerun as rr

        if fb.queue_size == self._queue_size:
            return
        self._queue_size = fb.queue_size
        stamp(self.rec)
        self.rec.log("metrics/step_control/queue_size", rr.Scalars(float(fb.queue_size)))
        if "remaining_s" in (fb.timing or {}):
            self.rec.log("metrics/step_control/time_to_go_s", rr.Scalars(float(fb.timing["remaining_s"])))

    def text(self, message: str, level: str = "INFO") -> None:
        if self.rec is None:
            return
        import rerun as rr

        stamp(self.rec)
        self.rec.log("log/step_control", rr.TextLog(message, level=getattr(rr.TextLogLevel, level, "INFO")))
