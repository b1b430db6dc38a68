"""Rerun logging of execution: queued, executing and executed steps as foot boxes, the state, the queue size.

Entities: ``world/robot/steps/queued``, ``world/robot/steps/executing``, ``world/robot/steps/executed`` (the
last ``MAX_EXECUTED``), ``world/robot/feet``, ``log/step_control`` (text) and
``metrics/step_control/queue_size``. Every call is a no-op without a recording.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, Iterable

from common.model.messages import Feet, Foot, Step

FOOT_HALF = (0.13, 0.07, 0.01)
MAX_EXECUTED = 500
COLORS = {"queued": (120, 160, 255), "executing": (255, 200, 0), "executed": (80, 200, 80), "feet": (230, 230, 230)}


class StepControlView:
    """Draws the step controller's progress into a RecordingStream (or nothing when it is None)."""

    def __init__(self, rec: Any | None):
        self.rec = rec
        self._executed: deque[Step] = deque(maxlen=MAX_EXECUTED)
        self._queued: dict[int, Step] = {}
        self._lock = threading.Lock()

    def _boxes(self, path: str, feet: Iterable[Foot], labels: list[str], color: tuple[int, int, int]) -> None:
        import rerun as rr

        feet = list(feet)
        self.rec.set_time("time", timestamp=time.time())
        if not feet:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        self.rec.log(path, rr.Boxes3D(centers=[f.pose.position.tolist() for f in feet], half_sizes=[FOOT_HALF] * len(feet),
                                      quaternions=[rr.Quaternion(xyzw=f.pose.orientation.tolist()) for f in feet],
                                      labels=labels, colors=[color] * len(feet)))

    def queued(self, steps: list[Step]) -> None:
        """The queue after a new walk or an update."""
        if self.rec is None:
            return
        with self._lock:
            self._queued = {s.index: s for s in steps}
            self._draw_queue()

    def _draw_queue(self) -> None:
        steps = [self._queued[i] for i in sorted(self._queued)]
        self._boxes("world/robot/steps/queued", [s.foot for s in steps], [str(s.index) for s in steps],
                    COLORS["queued"])

    def executing(self, step: Step) -> None:
        if self.rec is None:
            return
        with self._lock:
            self._queued.pop(step.index, None)
            self._draw_queue()
            self._boxes("world/robot/steps/executing", [step.foot], [str(step.index)], COLORS["executing"])

    def performed(self, step: Step | None, feet: Feet) -> None:
        if self.rec is None:
            return
        with self._lock:
            if step is not None:
                self._executed.append(step)
            done = list(self._executed)
            self._boxes("world/robot/steps/executed", [s.foot for s in done], [str(s.index) for s in done],
                        COLORS["executed"])
            self._boxes("world/robot/steps/executing", [], [], COLORS["executing"])
            self._boxes("world/robot/feet", [feet.left, feet.right], ["left", "right"], COLORS["feet"])

    def feedback(self, fb: Any) -> None:
        if self.rec is None:
            return
        import rerun as rr

        self.rec.set_time("time", timestamp=time.time())
        self.rec.log("metrics/step_control/queue_size", rr.Scalars(float(fb.queue_size)))

    def text(self, message: str, level: str = "INFO") -> None:
        if self.rec is None:
            return
        import rerun as rr

        self.rec.set_time("time", timestamp=time.time())
        self.rec.log("log/step_control", rr.TextLog(message, level=getattr(rr.TextLogLevel, level, "INFO")))
