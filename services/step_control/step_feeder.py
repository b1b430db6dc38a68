"""The executor's worker thread: sends queued steps to the controller plugin up to the lookahead, takes its start
and done reports, times out a step not reported in time and ends the walk when the queue runs out or a request
asks it to.

Every step passes the ``StepGate`` before it is sent; one that the actual stance misses by a little is moved
within reach (``step_adjust``); one that fails holds the queue at it (the steps handed ahead from it on are
withdrawn from a controller that can have them replaced) until a stitched plan replaces it, or
``step_control/max_hold`` runs out and the walk fails saying why. A step handed ahead and replaced in the queue
before the controller started it is sent again: the controller takes the newer one.
"""
from __future__ import annotations

import time

from common.model.errors import ErrorCode
from common.model.messages import Foot, Step, other_leg
from services.step_control.landings import Landing
from services.step_control.step_adjust import adjusted_step
from services.step_control.step_gate import LANDING, MAP_CHECK, StepGate, same_step
from services.step_control.walk_feedback import WALKING, State
from services.step_control.walk_state import WalkState


class StepFeeder:
    """Feeds one WalkState's queue to its controller plugin; ``run`` is the worker thread's loop."""

    def __init__(self, walk: WalkState):
        self.walk = walk
        self.gate = StepGate(walk)
        self._adjusted: set[tuple[int, int]] = set()  # (walk, step) moved once already: not again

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

    def on_started(self, index: int) -> None:
        """The controller started step ``index``: from now on it can no longer be replaced."""
        w = self.walk
        with w.cv:
            if w.state not in WALKING or index <= w.last_started:
                return
            version = w.handed.pop(index, None) or w.sent_versions.get(index)
            if version is None:
                return
            for i in [i for i in w.handed if i < index]:
                del w.handed[i]
            w.last_started = index
            w.last_sent = max(w.last_sent, index)
            w.publish(f"step {index} started")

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
        w = self.walk
        self._send_ready_steps()
        if w.state != State.ACTIVE:
            return
        nxt = w.last_performed + 1
        if not w.in_flight():
            if w.requested == "pause":
                w.requested = None
                w.end_hold()
                w.set_state(State.PAUSED, f"paused after step {w.last_performed}")
            elif w.requested == "stop":
                w.plugin.stop(False)
                w.finish_walk(State.FINISHED, f"stopped after step {w.last_performed}", stopped=True)
            elif nxt not in w.queue:
                w.plugin.stop(False)
                w.finish_walk(State.FINISHED, f"walk {w.walk_id} finished at step {w.last_performed}")
            elif w.hold is not None and w.hold.age() > w.params.max_hold:
                hold = w.hold
                w.plugin.stop(False)
                w.finish_walk(State.FAILED, f"held before step {hold.index} for {hold.age():.1f} s and no plan "
                                            f"replaced it: {hold.reason}", code=ErrorCode.INVALID_STEP.value)
            else:
                w.cv.wait(0.05)
            return
        if nxt in w.reports:
            ok, message, foot = w.reports.pop(nxt)
            self._performed(nxt, ok, message, foot)
            return
        left = (w.deadline or 0.0) - time.monotonic()
        if left <= 0:
            w.plugin.stop(True)
            w.finish_walk(State.FAILED, f"step {nxt} was not reported done in time", code=ErrorCode.TIMEOUT.value)
            return
        w.cv.wait(min(left, 0.25))

    def _send_ready_steps(self) -> None:
        """Send (or replace) every step up to the lookahead that passes the gate; hold at the first that does not."""
        w = self.walk
        i = w.last_started + 1
        while i <= w.last_performed + w.params.lookahead:
            step = w.queue.get(i)
            if step is None:
                self._withdraw(i - 1)
                break
            sent = w.handed.get(i)
            if sent is None and w.requested is not None:
                break
            why = self.gate.why_not(step)
            if why is not None and why[0] == LANDING and sent is None and self._adjust(step):
                continue  # moved within reach: the gate looks at it again (its map check comes first)
            if why is not None and why[0] == MAP_CHECK and sent is not None:
                break  # handed on the last version's verdict: kept while the newest one's check is out
            if why is not None:
                self._withdraw(i - 1)
                w.start_hold(i, *why)
                return
            if sent is None or not same_step(sent, step):
                self._send(step, replaced=sent is not None)
            i += 1
        if w.hold is not None and w.hold.index < i:
            held = w.hold.index
            w.end_hold()
            w.publish(f"step {held} is no longer held")

    def _adjust(self, step: Step) -> bool:
        """Move ``step``, held because the foot before it landed off its plan, the least within
        ``step_control/max_adjustment`` that the actual stance can reach (and the next step from it); False when
        the stance foot is still in flight or no such move exists."""
        w = self.walk
        key = (w.walk_id, step.index)
        if w.reach is None or step.index - 1 > w.last_performed or w.params.max_adjustment <= 0 or \
                key in self._adjusted:
            return False
        stance = w.feet[other_leg(step.foot.leg)]
        found = adjusted_step(step, stance, w.queue.get(step.index + 1), w.reach, w.params.max_adjustment,
                              w.params.max_adjustment_yaw)
        if found is None:
            return False
        new, dist, turn = found
        self._adjusted.add(key)
        w.queue.replace_step(new)
        w.verdicts.pop(step.index, None)
        if w.journal is not None:
            w.journal.update(w.walk_id, [s.to_dict() for s in w.queue.steps() if s.index > w.last_performed])
        w.emit("update", {"walk_id": w.walk_id, "steps": w.queue.steps(), "pivot": step.index - 1})
        turned = f" and turned {turn:+.2f} rad" if turn else ""
        w.publish(f"step {step.index} moved {dist:.3f} m{turned} to be reachable from where step {step.index - 1} "
                  "landed")
        return True

    def _send(self, step: Step, replaced: bool) -> None:
        w = self.walk
        if w.journal is not None and not replaced:
            w.journal.sent(w.walk_id, step.index)
        if w.plugin.replaces_until_started:
            w.handed[step.index] = step.copy()
        else:
            w.last_started = step.index
        w.sent_versions[step.index] = step.copy()
        w.last_sent = max(w.last_sent, step.index)
        if step.index == w.last_performed + 1 and w.deadline is None:
            w.step_began = time.monotonic()
            w.deadline = w.step_began + self._timeout_for(step)
        elif step.index == w.last_performed + 1 and replaced:  # a longer step replaces it: its time counts
            w.deadline = max(w.deadline, w.step_began + self._timeout_for(step))
        w.plugin.execute_step(step)
        w.emit("sent", {"step": step, "replaced": replaced})
        w.publish(f"step {step.index} {'replaced' if replaced else 'sent'}")

    def _withdraw(self, after: int) -> None:
        """Take back the steps handed ahead with an index above ``after`` that have not started."""
        w = self.walk
        gone = sorted(i for i in w.handed if i > after)
        if not gone:
            return
        for i in gone:
            del w.handed[i]
        w.plugin.withdraw(after)
        w.last_sent = max([w.last_started, *w.handed])
        if not w.in_flight():
            w.deadline = None
        w.publish(f"step{'s' if len(gone) > 1 else ''} {', '.join(map(str, gone))} withdrawn")

    def _performed(self, index: int, ok: bool, message: str, foot: Foot | None) -> None:
        w = self.walk
        step = w.queue.get(index)
        if not ok:
            w.plugin.stop(True)
            w.finish_walk(State.FAILED, f"step {index} failed: {message or 'reported by the controller'}",
                          code=ErrorCode.INVALID_STEP.value)
            return
        w.handed.pop(index, None)
        w.last_started = max(w.last_started, index)
        w.last_performed = index
        landing = None
        if step is not None:
            landing = Landing.of(index, step.foot, foot, w.params.landing_tolerance)
            w.land(landing)
        if w.journal is not None:
            w.journal.performed(w.walk_id, index, w.feet.to_dict(), landing.to_dict() if landing is not None else None)
        w.queue.remove_through(index)
        for i in [i for i in w.sent_versions if i <= index]:
            del w.sent_versions[i]
        nxt = w.queue.get(index + 1)
        w.step_began = time.monotonic()
        w.deadline = w.step_began + self._timeout_for(nxt) if nxt is not None and \
            nxt.index <= w.last_sent else None
        w.emit("performed", {"step": step, "feet": w.feet.copy(), "landing": landing})
        w.publish(f"step {index} performed" + (f", landed {landing.position_error:.3f} m / "
                                                f"{abs(landing.yaw_error):.3f} rad off its plan"
                                                if landing is not None and landing.off else ""))
