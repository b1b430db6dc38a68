"""The executor's worker thread: sends queued steps to the controller plugin up to the lookahead, takes its done
reports, times out a step not reported in time and ends the walk when the queue runs out or a hold asks it to."""
from __future__ import annotations

import time

from common.model.errors import ErrorCode
from common.model.messages import Foot, Step
from services.step_control.landings import Landing
from services.step_control.walk_feedback import WALKING, State
from services.step_control.walk_state import WalkState


class StepFeeder:
    """Feeds one WalkState's queue to its controller plugin; ``run`` is the worker thread's loop."""

    def __init__(self, walk: WalkState):
        self.walk = walk

    def _timeout_for(self, step: Step) -> float:
        params = self.walk.params
        return self.walk.plugin.expected_duration(step) * params.timeout_factor + params.timeout_margin

    def on_report(self, index: int, ok: bool, message: str, foot: Foot | None = None) -> None:
        """The controller's done report for step ``index`` (taken while it is in flight in the active walk), with
        the foot as it landed when the controller knows it."""
        with self.walk.cv:
            if self.walk.state == State.ACTIVE and self.walk.last_performed < index <= self.walk.last_sent:
                self.walk.reports[index] = (ok, message, foot)
                self.walk.cv.notify_all()

    def run(self) -> None:
        """The worker thread: cycle while a walk is ACTIVE, until the executor closes."""
        with self.walk.cv:
            while not self.walk.closed:
                if self.walk.state != State.ACTIVE:
                    self.walk.cv.wait(0.2)
                    continue
                try:
                    self._cycle()
                except Exception as e:  # a controller plugin that raises fails the walk, not the service
                    if self.walk.state in WALKING:
                        self.walk.finish_walk(State.FAILED, f"step controller error: {e}",
                                              code=ErrorCode.INTERNAL.value)

    def _cycle(self) -> None:
        self._send_ready_steps()
        if self.walk.state != State.ACTIVE:
            return
        nxt = self.walk.last_performed + 1
        if self.walk.last_sent < nxt:
            if self.walk.hold == "pause":
                self.walk.hold = None
                self.walk.set_state(State.PAUSED, f"paused after step {self.walk.last_performed}")
            elif self.walk.hold == "stop":
                self.walk.plugin.stop(False)
                self.walk.finish_walk(State.FINISHED, f"stopped after step {self.walk.last_performed}", stopped=True)
            elif nxt not in self.walk.queue:
                self.walk.plugin.stop(False)
                self.walk.finish_walk(State.FINISHED,
                                      f"walk {self.walk.walk_id} finished at step {self.walk.last_performed}")
            else:
                self.walk.cv.wait(0.05)
            return
        if nxt in self.walk.reports:
            ok, message, foot = self.walk.reports.pop(nxt)
            self._performed(nxt, ok, message, foot)
            return
        left = (self.walk.deadline or 0.0) - time.monotonic()
        if left <= 0:
            self.walk.plugin.stop(True)
            self.walk.finish_walk(State.FAILED, f"step {nxt} was not reported done in time",
                                  code=ErrorCode.TIMEOUT.value)
            return
        self.walk.cv.wait(left)

    def _send_ready_steps(self) -> None:
        while self.walk.hold is None and self.walk.last_sent < self.walk.last_performed + self.walk.params.lookahead:
            step = self.walk.queue.get(self.walk.last_sent + 1)
            if step is None:
                return
            if self.walk.journal is not None:
                self.walk.journal.sent(self.walk.walk_id, step.index)
            self.walk.last_sent = step.index
            if step.index == self.walk.last_performed + 1:
                self.walk.deadline = time.monotonic() + self._timeout_for(step)
            self.walk.plugin.execute_step(step)
            self.walk.emit("sent", {"step": step})
            self.walk.publish(f"step {step.index} sent")

    def _performed(self, index: int, ok: bool, message: str, foot: Foot | None) -> None:
        step = self.walk.queue.get(index)
        if not ok:
            self.walk.plugin.stop(True)
            self.walk.finish_walk(State.FAILED, f"step {index} failed: {message or 'reported by the controller'}",
                                  code=ErrorCode.INVALID_STEP.value)
            return
        self.walk.last_performed = index
        landing = None
        if step is not None:
            landing = Landing.of(index, step.foot, foot, self.walk.params.landing_tolerance)
            self.walk.land(landing)
        if self.walk.journal is not None:
            self.walk.journal.performed(self.walk.walk_id, index, self.walk.feet.to_dict(),
                                        landing.to_dict() if landing is not None else None)
        self.walk.queue.remove_through(index)
        nxt = self.walk.queue.get(index + 1)
        self.walk.deadline = time.monotonic() + self._timeout_for(nxt) if nxt is not None and \
            nxt.index <= self.walk.last_sent else None
        self.walk.emit("performed", {"step": step, "feet": self.walk.feet.copy(), "landing": landing})
        self.walk.publish(f"step {index} performed" + (f", landed {landing.position_error:.3f} m / "
                                                        f"{abs(landing.yaw_error):.3f} rad off its plan"
                                                        if landing is not None and landing.off else ""))
