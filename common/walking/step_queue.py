"""A bounded, thread-safe queue of steps keyed by step index, with plan loading and stitching at a pivot.

The step controller keeps the steps still to be performed here; the planner's stitch uses the same merge
(``common.walking.stitching``). Every mutation is all or nothing: an error leaves the queue exactly as it was.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

from common.model.errors import ErrorCode
from common.model.messages import Step
from common.walking.reachability import ReachabilityModel
from common.walking.stitching import StitchError, StitchResult, stitch_steps, validate_steps


class StepQueue:
    """Steps by index (consecutive, alternating legs), at most ``max_size`` of them."""

    def __init__(self, max_size: int = 10000):
        self.max_size = int(max_size)
        self._steps: dict[int, Step] = {}
        self._lock = threading.RLock()

    def __len__(self) -> int:
        with self._lock:
            return len(self._steps)

    def __contains__(self, index: int) -> bool:
        with self._lock:
            return index in self._steps

    def _check_size(self, n: int) -> None:
        if n > self.max_size:
            raise StitchError(ErrorCode.INVALID_REQUEST, f"{n} steps exceed the step queue's limit of "
                              f"{self.max_size}", "steps")

    def load(self, steps: Iterable[Step]) -> list[int]:
        """Replace the whole queue with ``steps`` (validated); returns their indices."""
        new = validate_steps(steps, "plan")
        if not new:
            raise StitchError(ErrorCode.INCONSISTENT_STEP_PLAN, "the plan has no steps", "steps")
        self._check_size(len(new))
        with self._lock:
            self._steps = {s.index: s.copy() for s in new}
            return sorted(self._steps)

    def stitch(self, steps: Iterable[Step], first_changeable: int, reach: ReachabilityModel | None,
               anchor: Step | None = None) -> StitchResult:
        """Stitch ``steps`` in at the pivot max(first_changeable, their first index); steps before it never change.

        Every new step from the pivot on must be reachable by ``reach`` (None: not checked). ``anchor`` is a step
        already performed (no longer queued) that may serve as the pivot, as it actually landed; it is not queued."""
        with self._lock:
            current = dict(self._steps)
            if anchor is not None:
                current[anchor.index] = anchor
            res = stitch_steps(current, steps, first_changeable, reach)
            kept = [s for s in res.steps if anchor is None or s.index != anchor.index]
            self._check_size(len(kept))
            self._steps = {s.index: s for s in kept}
            return res

    def replace_step(self, step: Step) -> None:
        """Put ``step`` in place of the queued step of its index and leg (KeyError when there is none)."""
        with self._lock:
            old = self._steps[step.index]
            if old.foot.leg != step.foot.leg:
                raise KeyError(f"step {step.index} moves the {old.foot.leg} foot, not the {step.foot.leg}")
            self._steps[step.index] = step.copy()

    def get(self, index: int) -> Step | None:
        """A copy of the step with this index, or None."""
        with self._lock:
            s = self._steps.get(index)
            return s.copy() if s is not None else None

    def steps(self) -> list[Step]:
        """Copies of every queued step, by index."""
        with self._lock:
            return [self._steps[i].copy() for i in sorted(self._steps)]

    def total(self, value: Callable[[Step], float]) -> float:
        """The sum of ``value(step)`` over the queued steps (read in place: ``value`` must not change them)."""
        with self._lock:
            return float(sum(value(s) for s in self._steps.values()))

    def indices(self) -> list[int]:
        with self._lock:
            return sorted(self._steps)

    @property
    def first_index(self) -> int | None:
        with self._lock:
            return min(self._steps) if self._steps else None

    @property
    def last_index(self) -> int | None:
        with self._lock:
            return max(self._steps) if self._steps else None

    def remove_through(self, index: int) -> int:
        """Drop every step with an index <= ``index`` (performed steps); returns how many were dropped."""
        with self._lock:
            gone = [i for i in self._steps if i <= index]
            for i in gone:
                del self._steps[i]
            return len(gone)

    def clear(self) -> None:
        with self._lock:
            self._steps.clear()
