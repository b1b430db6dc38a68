"""When each queued step of a walk will be sent (``WalkClock``), from step control's feedback: the replan loop sizes
its budgets and pivots by it (DESIGN section 16).
"""
from __future__ import annotations

import math
from typing import Any

from common.model.messages import Step


class WalkClock:
    """When each queued step will be sent, from the feedback: the in-flight step's start and the observed pace
    (real step time / planned step_duration, which a simulated controller scales by its speed factor)."""

    def __init__(self, initial_ratio: float = 0.5):
        self.ratio = initial_ratio
        self.samples = 0
        self.flight: tuple[int, float] | None = None  # (index, time it was seen sent)
        self._performed: tuple[int, float] | None = None

    def observe(self, fb: dict[str, Any], steps: dict[int, Step], now: float) -> None:
        last_sent = int(fb.get("first_changeable", 0)) - 1
        done = int(fb.get("last_performed", -1))
        if last_sent > done and (self.flight is None or self.flight[0] != done + 1):
            self.flight = (done + 1, now)
        if self._performed is not None and done > self._performed[0] and done in steps:
            period = (now - self._performed[1]) / max(done - self._performed[0], 1)
            nominal = max(steps[done].step_duration, 1e-3)
            sample = min(max(period / nominal, 0.02), 5.0)
            self.ratio = sample if self.samples == 0 else 0.5 * self.ratio + 0.5 * sample
            self.samples += 1
        if self._performed is None or done != self._performed[0]:
            self._performed = (done, now)

    def restart(self) -> None:
        """The robot stood still: the next step period says nothing about the pace."""
        self._performed = None

    def duration(self, step: Step) -> float:
        return step.step_duration * self.ratio

    def until_sent(self, index: int, fb: dict[str, Any], steps: dict[int, Step], now: float) -> float:
        """Seconds until step ``index`` (not sent yet) is sent (lookahead 1: when the step before it is done)."""
        if fb.get("state") == "PAUSED" or fb.get("pause_requested"):
            return math.inf
        fc = int(fb.get("first_changeable", 0))
        done = int(fb.get("last_performed", -1))
        if index < fc:
            return -1.0
        t = 0.0
        if fc - 1 > done and self.flight is not None and self.flight[0] == fc - 1 and fc - 1 in steps:
            t = max(0.0, self.flight[1] + self.duration(steps[fc - 1]) - now)
        for i in range(fc, index):
            if i in steps:
                t += self.duration(steps[i])
        return t
