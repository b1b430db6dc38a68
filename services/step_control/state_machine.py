"""The step controller's state machine: feeds queued steps to a StepControllerPlugin and tracks progress.

States: NOT_READY (no controller plugin) -> READY -> ACTIVE <-> PAUSED -> FINISHED | FAILED.

- ``execute`` in READY, FINISHED or FAILED starts a new walk; in ACTIVE or PAUSED it stitches the plan into
  the queue at the first changeable step (steps already sent never change).
- ``pause``: no further step is sent; once the steps in flight are done the state is PAUSED. ``resume``
  continues. Updates are accepted while PAUSED.
- ``stop`` (soft): the step in flight finishes, then the walk ends as FINISHED with ``stopped`` set.
- ``emergency_stop``: the controller is told to halt at once and the walk ends as FAILED.
- A new walk whose ``plan.start`` is farther than ``start_tolerance`` from the robot's feet is refused
  (INVALID_START); a negative tolerance turns the check off.
- A step not reported done within ``timeout_factor x expected duration + timeout_margin`` fails the walk.
- Feedback indices never decrease within a walk: ``currently_executing`` is the step in flight, or the last
  performed one while none is in flight; ``first_changeable`` = last sent + 1.
- A journal (optional) records every walk, update, sent and performed step; after a crash an unfinished walk
  comes back as PAUSED with ``recovered`` set, and ``resume`` continues after the last performed step.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, Step, StepPlan
from common.pluginlib.params import ParameterSet
from common.walking.reachability import ReachabilityModel
from common.walking.reachability_sets import ReachabilitySets
from common.walking.step_queue import StepQueue
from common.walking.stitching import StitchError, check_steps_reachable
from services.step_control.controller_plugins import StepControllerPlugin
from services.step_control.journal import Journal


class State(str, Enum):
    NOT_READY = "NOT_READY"
    READY = "READY"
    ACTIVE = "ACTIVE"
    PAUSED = "PAUSED"
    FINISHED = "FINISHED"
    FAILED = "FAILED"


WALKING = (State.ACTIVE, State.PAUSED)
MAX_STEP_STATUS = 64


@dataclass
class ExecutorParams:
    """Timing and safety settings of the executor (``step_control/*`` and ``stitching/*`` of the parameter set)."""

    lookahead: int = 1
    timeout_factor: float = 2.0
    timeout_margin: float = 0.5
    max_queue: int = 10000
    check_reachability: bool = True
    start_tolerance: float = 0.05
    start_yaw_tolerance: float = 0.15

    @classmethod
    def from_params(cls, p: ParameterSet) -> ExecutorParams:
        """Read and check the settings; ValueError names a bad one."""
        out = cls(lookahead=p.get_int("step_control/lookahead", 1),
                  timeout_factor=p.get_float("step_control/timeout_factor", 2.0),
                  timeout_margin=p.get_float("step_control/timeout_margin", 0.5),
                  max_queue=p.get_int("step_control/max_queue", 10000),
                  check_reachability=p.get_bool("stitching/check_reachability", True),
                  start_tolerance=p.get_float("step_control/start_tolerance", 0.05),
                  start_yaw_tolerance=p.get_float("step_control/start_yaw_tolerance", 0.15))
        if out.lookahead < 1:
            raise ValueError("step_control/lookahead must be >= 1")
        if out.timeout_factor <= 0 or out.timeout_margin < 0:
            raise ValueError("step_control/timeout_factor must be > 0 and timeout_margin >= 0")
        return out


@dataclass
class Feedback:
    """Progress of the current (or last) walk, as published on ``{ns}/step_control/feedback``."""

    seq: int
    state: str
    walk_id: int
    plan_id: str
    last_performed: int
    currently_executing: int
    first_changeable: int
    queue_size: int
    queue_first: int
    queue_last: int
    pause_requested: bool
    stop_requested: bool
    stopped: bool
    recovered: bool
    error_code: str
    message: str
    controller: str
    stamp: float
    steps: list[dict[str, Any]] = field(default_factory=list)
    navigation: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def standing_feet(separation: float = 0.22) -> Feet:
    """Feet side by side at the origin facing +x (where a simulated robot starts)."""
    return Feet.from_pose(Pose(), separation)


EventListener = Callable[[str, dict[str, Any]], None]
#: The reachability model to check a plan with (the one of the parameter set it was planned with).
ReachabilityFor = Callable[[StepPlan], ReachabilityModel]


def shipped_reachability() -> ReachabilityFor:
    """Reachability by the shipped parameter set a plan names (``default`` when it names none), for an executor
    without a params service: the same lookup the service makes, without the fetch."""
    from common.pluginlib.config import parameter_sets
    return ReachabilitySets(shipped=parameter_sets).model_for


class StepExecutor:
    """Runs walks on one worker thread; every public method is thread-safe and returns promptly."""

    def __init__(self, params: ExecutorParams | None = None, journal: Journal | None = None,
                 feet: Feet | None = None, listener: EventListener | None = None,
                 reachability: ReachabilityFor | None = None):
        self.params = params or ExecutorParams()
        self.reachability = reachability or shipped_reachability()
        self.journal = journal
        self._listener = listener
        self._cv = threading.Condition(threading.RLock())
        self._queue = StepQueue(self.params.max_queue)
        self._plugin: StepControllerPlugin | None = None
        self._state = State.NOT_READY
        self._feet = feet or standing_feet()
        self._walk_id = 0
        self._plan_id = ""
        self._last_performed = -1
        self._last_sent = -1
        self._hold: str | None = None
        self._stopped = False
        self._recovered = False
        self._error_code = ""
        self._message = ""
        self._seq = 0
        self._deadline: float | None = None
        self._reports: dict[int, tuple[bool, str]] = {}
        self._navigation: dict[str, Any] = {}
        self._closed = False
        if journal is not None:
            self._recover(journal)
        self._thread = threading.Thread(target=self._run, name="step-executor", daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------- configuration

    def set_controller(self, plugin: StepControllerPlugin, session: Any = None, ns: str = "footstep") -> None:
        """Use ``plugin`` for the next walk; refused (BUSY) while a walk is ACTIVE or PAUSED."""
        with self._cv:
            if self._state in WALKING:
                raise ServiceError(ErrorCode.BUSY, f"cannot swap the controller while {self._state.value}")
            plugin.attach(self._on_report, session, ns)
            old, self._plugin = self._plugin, plugin
            if self._state == State.NOT_READY and self._recovered:
                self._set_state(State.PAUSED, self._message)
            elif self._state == State.NOT_READY:
                self._set_state(State.READY, "controller ready")
            self._emit("controller", {"name": plugin.name})
        if old is not None and old is not plugin:
            old.close()

    def set_params(self, params: ExecutorParams) -> None:
        """New executor settings, used from the next walk or update on."""
        with self._cv:
            self.params = params

    @property
    def controller(self) -> StepControllerPlugin | None:
        return self._plugin

    @property
    def state(self) -> State:
        return self._state

    def is_walking(self) -> bool:
        return self._state in WALKING

    # ----------------------------------------------------------------- requests

    def execute(self, plan: StepPlan, mode: str = "auto") -> dict[str, Any]:
        """Start a walk with ``plan`` or stitch it into the running one; ServiceError if refused (nothing changes).

        Every step is checked with the reachability of the plan's parameter set (``stitching/check_reachability``
        turns it off): a new walk from its start stance on, an update from the queued pivot on."""
        reach = self.reachability(plan) if self.params.check_reachability else None  # may ask params: no lock
        with self._cv:
            if mode not in ("auto", "new", "update"):
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"unknown mode {mode!r}", "mode")
            if self._state == State.NOT_READY or self._plugin is None:
                raise ServiceError(ErrorCode.NO_PLUGIN_AVAILABLE, "no step controller plugin is loaded")
            walking = self._state in WALKING
            if walking and mode == "new":
                raise ServiceError(ErrorCode.BUSY, f"a walk is {self._state.value}; stop it or send an update")
            if not walking and mode == "update":
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"nothing to update: the state is {self._state.value}",
                                   "mode")
            if walking:
                return self._update(plan, reach)
            return self._start(plan, reach)

    def _check_start(self, plan: StepPlan, feet: Feet) -> None:
        if plan.start is None or self.params.start_tolerance < 0:
            return
        for leg in ("left", "right"):
            want, have = plan.start[leg].pose, feet[leg].pose
            dist = float(np.linalg.norm(want.position - have.position))
            dyaw = abs(float(geo.wrap_angle(want.yaw - have.yaw)))
            if dist > self.params.start_tolerance or dyaw > self.params.start_yaw_tolerance:
                raise ServiceError(ErrorCode.INVALID_START,
                                   f"the plan starts with the {leg} foot at ({want.x:.3f}, {want.y:.3f}, {want.z:.3f}) "
                                   f"but the robot's {leg} foot is at ({have.x:.3f}, {have.y:.3f}, {have.z:.3f}) "
                                   f"({dist:.3f} m, {dyaw:.3f} rad away; tolerance {self.params.start_tolerance} m, "
                                   f"{self.params.start_yaw_tolerance} rad); plan from {{ns}}/robot/feet",
                                   f"plan/start/{leg}")

    def _start(self, plan: StepPlan, reach: ReachabilityModel | None) -> dict[str, Any]:
        feet = self._plugin.feet() or self._feet
        self._check_start(plan, feet)
        queue = StepQueue(self.params.max_queue)
        indices = queue.load(plan.steps)
        if reach is not None:
            check_steps_reachable(queue.steps(), reach, plan.start if plan.start is not None else feet)
        if self.journal is not None:
            self.journal.start_walk(self._walk_id + 1, plan.to_dict(), feet.to_dict())
        self._queue = queue
        first = indices[0]
        self._walk_id += 1
        self._plan_id = plan.id
        self._last_performed = self._last_sent = first - 1
        self._hold, self._stopped, self._recovered = None, False, False
        self._error_code, self._message = "", ""
        self._reports.clear()
        self._navigation = {}
        self._deadline = None
        self._feet = feet
        self._plugin.start_walk(feet)
        self._emit("walk", {"walk_id": self._walk_id, "steps": self._queue.steps()})
        self._set_state(State.ACTIVE, f"walk {self._walk_id}: {len(indices)} steps {first}..{indices[-1]}")
        return {"accepted": True, "walk_id": self._walk_id, "stitched": False, "first_index": first,
                "last_index": indices[-1], "queue_size": len(self._queue)}

    def _update(self, plan: StepPlan, reach: ReachabilityModel | None) -> dict[str, Any]:
        res = self._queue.stitch(plan.steps, self._last_sent + 1, reach)
        if plan.id:
            self._plan_id = plan.id
        if self.journal is not None:
            self.journal.update(self._walk_id, [s.to_dict() for s in res.steps])
        self._emit("update", {"walk_id": self._walk_id, "steps": self._queue.steps(), "pivot": res.pivot})
        self._publish(f"plan stitched at step {res.pivot}")
        self._cv.notify_all()
        return {"accepted": True, "walk_id": self._walk_id, "stitched": True, "pivot": res.pivot,
                "replaced": res.replaced, "added": res.added, "removed": res.removed,
                "first_index": self._queue.first_index, "last_index": self._queue.last_index,
                "queue_size": len(self._queue)}

    def pause(self) -> dict[str, Any]:
        """Finish the steps in flight, then hold (PAUSED)."""
        with self._cv:
            if self._state == State.ACTIVE:
                self._hold = "pause"
                self._publish("pause requested")
                self._cv.notify_all()
            elif self._state != State.PAUSED:
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"cannot pause in state {self._state.value}")
            return self._ack()

    def resume(self) -> dict[str, Any]:
        """Continue a paused (or recovered) walk, or cancel a pending pause."""
        with self._cv:
            if self._state == State.PAUSED:
                if self._recovered:
                    self._plugin.start_walk(self._feet)
                    self._recovered = False
                self._hold = None
                self._set_state(State.ACTIVE, "resumed")
            elif self._state == State.ACTIVE and self._hold == "pause":
                self._hold = None
                self._publish("pause cancelled")
            elif self._state != State.ACTIVE:
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"nothing to resume in state {self._state.value}")
            self._cv.notify_all()
            return self._ack()

    def stop(self) -> dict[str, Any]:
        """Soft stop: the step in flight finishes, then the walk ends as FINISHED (``stopped``)."""
        with self._cv:
            if self._state == State.ACTIVE:
                self._hold = "stop"
                self._publish("stop requested")
            elif self._state == State.PAUSED:
                self._finish_walk(State.FINISHED, "stopped while paused", stopped=True)
            self._cv.notify_all()
            return self._ack()

    def emergency_stop(self) -> dict[str, Any]:
        """Halt now: the controller drops the step in flight and the walk ends as FAILED."""
        with self._cv:
            if self._state in WALKING:
                try:
                    self._plugin.stop(True)
                finally:
                    self._finish_walk(State.FAILED, "emergency stop", stopped=True, code=ErrorCode.CANCELLED.value)
            self._cv.notify_all()
            return self._ack()

    def _ack(self) -> dict[str, Any]:
        return {"accepted": True, "state": self._state.value, "feedback": self._feedback().to_dict()}

    # ----------------------------------------------------------------- feedback

    def feedback(self) -> Feedback:
        with self._cv:
            return self._feedback()

    def _feedback(self) -> Feedback:
        q = self._queue
        return Feedback(seq=self._seq, state=self._state.value, walk_id=self._walk_id, plan_id=self._plan_id,
                        last_performed=self._last_performed,
                        currently_executing=min(self._last_sent, self._last_performed + 1),
                        first_changeable=self._last_sent + 1, queue_size=len(q),
                        queue_first=q.first_index if q.first_index is not None else -1,
                        queue_last=q.last_index if q.last_index is not None else -1,
                        pause_requested=self._hold == "pause", stop_requested=self._hold == "stop",
                        stopped=self._stopped, recovered=self._recovered, error_code=self._error_code,
                        message=self._message, controller=self._plugin.name if self._plugin else "",
                        stamp=time.time(), steps=self._step_status(), navigation=dict(self._navigation))

    def _step_status(self) -> list[dict[str, Any]]:
        out = []
        for i in self._queue.indices()[:MAX_STEP_STATUS]:
            status = ("executing" if i == self._last_performed + 1 else "sent") if i <= self._last_sent else "queued"
            out.append({"index": i, "status": status})
        return out

    def set_navigation(self, progress: dict[str, Any]) -> None:
        """The navigating client's progress (replans, waits, distance to go), repeated in the feedback."""
        with self._cv:
            self._navigation = dict(progress)
            self._publish()

    def feet(self) -> Feet:
        """The robot's current feet (from the controller when it knows them)."""
        with self._cv:
            f = self._plugin.feet() if self._plugin is not None else None
            return (f or self._feet).copy()

    def queued_steps(self) -> list[Step]:
        return self._queue.steps()

    def wait_for(self, predicate: Callable[[Feedback], bool], timeout: float) -> Feedback:
        """Block until ``predicate(feedback)`` holds; TimeoutError otherwise (for tools and tests)."""
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                fb = self._feedback()
                if predicate(fb):
                    return fb
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"condition not met within {timeout} s; last feedback {fb}")
                self._cv.wait(min(left, 0.05))

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=2.0)
        if self._plugin is not None:
            self._plugin.close()
        if self.journal is not None:
            self.journal.close()

    # ----------------------------------------------------------------- internals

    def _emit(self, kind: str, data: dict[str, Any]) -> None:
        if self._listener is not None:
            try:
                self._listener(kind, data)
            except Exception:  # an observer (logging, publishing) must never break execution
                pass

    def _publish(self, message: str | None = None) -> None:
        if message is not None:
            self._message = message
        self._seq += 1
        self._emit("feedback", {"feedback": self._feedback()})
        self._cv.notify_all()

    def _set_state(self, state: State, message: str) -> None:
        self._state = state
        self._emit("state", {"state": state.value, "message": message})
        self._publish(message)

    def _finish_walk(self, state: State, message: str, stopped: bool = False, code: str = "") -> None:
        self._hold, self._stopped, self._recovered = None, stopped, False
        self._error_code = code
        self._deadline = None
        if self.journal is not None:
            self.journal.end(self._walk_id, state.value, message)
        self._set_state(state, message)

    def _timeout_for(self, step: Step) -> float:
        return self._plugin.expected_duration(step) * self.params.timeout_factor + self.params.timeout_margin

    def _on_report(self, index: int, ok: bool, message: str) -> None:
        with self._cv:
            if self._state == State.ACTIVE and self._last_performed < index <= self._last_sent:
                self._reports[index] = (ok, message)
                self._cv.notify_all()

    def _run(self) -> None:
        with self._cv:
            while not self._closed:
                if self._state != State.ACTIVE:
                    self._cv.wait(0.2)
                    continue
                try:
                    self._cycle()
                except Exception as e:  # a controller plugin that raises fails the walk, not the service
                    if self._state in WALKING:
                        self._finish_walk(State.FAILED, f"step controller error: {e}", code=ErrorCode.INTERNAL.value)

    def _cycle(self) -> None:
        self._send_ready_steps()
        if self._state != State.ACTIVE:
            return
        nxt = self._last_performed + 1
        if self._last_sent < nxt:
            if self._hold == "pause":
                self._hold = None
                self._set_state(State.PAUSED, f"paused after step {self._last_performed}")
            elif self._hold == "stop":
                self._plugin.stop(False)
                self._finish_walk(State.FINISHED, f"stopped after step {self._last_performed}", stopped=True)
            elif nxt not in self._queue:
                self._plugin.stop(False)
                self._finish_walk(State.FINISHED, f"walk {self._walk_id} finished at step {self._last_performed}")
            else:
                self._cv.wait(0.05)
            return
        if nxt in self._reports:
            ok, message = self._reports.pop(nxt)
            self._performed(nxt, ok, message)
            return
        left = (self._deadline or 0.0) - time.monotonic()
        if left <= 0:
            self._plugin.stop(True)
            self._finish_walk(State.FAILED, f"step {nxt} was not reported done in time", code=ErrorCode.TIMEOUT.value)
            return
        self._cv.wait(left)

    def _send_ready_steps(self) -> None:
        while self._hold is None and self._last_sent < self._last_performed + self.params.lookahead:
            step = self._queue.get(self._last_sent + 1)
            if step is None:
                return
            if self.journal is not None:
                self.journal.sent(self._walk_id, step.index)
            self._last_sent = step.index
            if step.index == self._last_performed + 1:
                self._deadline = time.monotonic() + self._timeout_for(step)
            self._plugin.execute_step(step)
            self._emit("sent", {"step": step})
            self._publish(f"step {step.index} sent")

    def _performed(self, index: int, ok: bool, message: str) -> None:
        step = self._queue.get(index)
        if not ok:
            self._plugin.stop(True)
            self._finish_walk(State.FAILED, f"step {index} failed: {message or 'reported by the controller'}",
                              code=ErrorCode.INVALID_STEP.value)
            return
        self._last_performed = index
        if step is not None:
            f = self._plugin.feet()
            self._feet = f if f is not None else Feet(step.foot if step.foot.leg == "left" else self._feet.left,
                                                      step.foot if step.foot.leg == "right" else self._feet.right)
        if self.journal is not None:
            self.journal.performed(self._walk_id, index, self._feet.to_dict())
        self._queue.remove_through(index)
        nxt = self._queue.get(index + 1)
        self._deadline = time.monotonic() + self._timeout_for(nxt) if nxt is not None and \
            nxt.index <= self._last_sent else None
        self._emit("performed", {"step": step, "feet": self._feet.copy()})
        self._publish(f"step {index} performed")

    def _recover(self, journal: Journal) -> None:
        rec = journal.recover()
        if rec is None:
            return
        if rec.feet:
            try:
                self._feet = Feet.from_dict(rec.feet)
            except (KeyError, ValueError, TypeError):
                pass
        self._walk_id = rec.walk_id
        self._plan_id = str(rec.plan.get("id", ""))
        self._last_performed = self._last_sent = rec.last_performed
        if rec.ended:
            self._message = f"last walk {rec.walk_id} ended {rec.end_state} after step {rec.last_performed}"
            return
        remaining = [Step.from_dict(s) for s in rec.remaining()]
        if not remaining:
            self._message = f"recovered walk {rec.walk_id}: every step was performed"
            return
        try:
            self._queue.load(remaining)
        except StitchError:
            return
        self._recovered = True
        self._hold = None
        self._message = (f"recovered walk {rec.walk_id} after a restart: last performed step {rec.last_performed}, "
                         f"{len(remaining)} steps left; send resume to continue")
