"""The step controller's state machine: feeds queued steps to a StepControllerPlugin and tracks progress.

States: NOT_READY (no controller plugin) -> READY -> ACTIVE <-> PAUSED -> FINISHED | FAILED.

- ``execute`` in READY, FINISHED or FAILED starts a new walk; in ACTIVE or PAUSED it stitches the plan into
  the queue at the first changeable step, or at the last started one when the plan starts there (steps the
  controller started never change; a performed pivot is taken where its foot actually landed).
- ``pause``: no further step is sent; once the steps in flight are done the state is PAUSED. ``resume``
  continues. Updates are accepted while PAUSED.
- ``stop`` (soft): the step in flight finishes, then the walk ends as FINISHED with ``stopped`` set.
- ``emergency_stop``: the controller is told to halt at once and the walk ends as FAILED.
- A new walk whose ``plan.start`` is farther than ``start_tolerance`` from the robot's feet is refused
  (INVALID_START); a negative tolerance turns the check off.
- A step not reported done within ``timeout_factor x expected duration + timeout_margin`` fails the walk.
- A step is sent only if the actual stance can reach it and the newest map's check accepts it (``step_gate``,
  ``map_checks``); otherwise the queue holds at it until a stitched plan replaces it, or ``max_hold`` runs out.
- Feedback indices never decrease within a walk: ``currently_executing`` is the step in flight, or the last
  performed one while none is in flight; ``first_changeable`` = last started + 1 (a step handed ahead to a
  controller that replaces steps until it starts them stays changeable).
- A journal (optional) records every walk, update, sent and performed step; after a crash an unfinished walk
  comes back as PAUSED with ``recovered`` set, and ``resume`` continues after the last performed step.

``StepExecutor`` takes the requests; the walk's state and its transitions are ``walk_state.WalkState``, the worker
thread that sends the steps is ``step_feeder.StepFeeder``.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.model import geometry as geo
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Step, StepPlan, other_leg
from common.walking.reachability import ReachabilityModel
from common.walking.step_queue import StepQueue
from common.walking.stitching import check_steps_reachable
from services.step_control.controller_plugins import StepControllerPlugin
from services.step_control.executor_params import ExecutorParams, ReachabilityFor, shipped_reachability
from services.step_control.journal import Journal
from services.step_control.map_checks import LANES, PlanCheck, QueueChecks
from services.step_control.step_feeder import StepFeeder
from services.step_control.step_gate import HoldStats
from services.step_control.walk_feedback import WALKING, EventListener, Feedback, State
from services.step_control.walk_state import WalkState, standing_feet


class StepExecutor:
    """Runs walks on one worker thread; every public method is thread-safe and returns promptly."""

    def __init__(self, params: ExecutorParams | None = None, journal: Journal | None = None,
                 feet: Feet | None = None, listener: EventListener | None = None,
                 reachability: ReachabilityFor | None = None, plan_check: PlanCheck | None = None):
        self.walk = WalkState(params or ExecutorParams(), journal, feet or standing_feet(), listener)
        self.reachability = reachability or shipped_reachability()
        if journal is not None:
            self.walk.recover(journal)
        self._feeder = StepFeeder(self.walk)
        self._thread = threading.Thread(target=self._feeder.run, name="step-executor", daemon=True)
        self._thread.start()
        self.map_checks = QueueChecks(self.walk, plan_check)
        self._checkers: list[threading.Thread] = []
        if plan_check is not None:
            self.walk.checks_available = True
            for lane in LANES:
                t = threading.Thread(target=self.map_checks.run, args=(lambda: self.walk.closed, lane),
                                     name=f"step-map-checks-{lane}", daemon=True)
                t.start()
                self._checkers.append(t)

    # ----------------------------------------------------------------- configuration

    def set_controller(self, plugin: StepControllerPlugin, session: Any = None, ns: str = "footstep") -> None:
        """Use ``plugin`` for the next walk; refused (BUSY) while a walk is ACTIVE or PAUSED."""
        with self.walk.cv:
            if self.walk.state in WALKING:
                raise ServiceError(ErrorCode.BUSY, f"cannot swap the controller while {self.walk.state.value}")
            plugin.attach(self._feeder.on_report, session, ns, on_start=self._feeder.on_started)
            old, self.walk.plugin = self.walk.plugin, plugin
            if old is not plugin:
                self.walk.landed_reported = None
            if self.walk.state == State.NOT_READY and self.walk.recovered:
                self.walk.set_state(State.PAUSED, self.walk.message)
            elif self.walk.state == State.NOT_READY:
                self.walk.set_state(State.READY, "controller ready")
            self.walk.emit("controller", {"name": plugin.name})
        if old is not None and old is not plugin:
            old.close()

    def note_terrain(self, map_id: str, version: int) -> None:
        """The terrain service published map ``version`` (of ``map_id``): queued steps are checked against it."""
        self.map_checks.note_version(map_id, version)

    def set_params(self, params: ExecutorParams) -> None:
        """New executor settings, used from the next walk or update on."""
        with self.walk.cv:
            self.walk.params = params

    @property
    def controller(self) -> StepControllerPlugin | None:
        return self.walk.plugin

    @property
    def state(self) -> State:
        return self.walk.state

    def is_walking(self) -> bool:
        return self.walk.state in WALKING

    # ----------------------------------------------------------------- requests

    def execute(self, plan: StepPlan, mode: str = "auto") -> dict[str, Any]:
        """Start a walk with ``plan`` or stitch it into the running one; ServiceError if refused (nothing changes).

        Every step is checked with the reachability of the plan's parameter set (``stitching/check_reachability``
        turns it off): a new walk from its start stance on, an update from the queued pivot on."""
        reach = self.reachability(plan) if self.walk.params.check_reachability else None  # may ask params: no lock
        with self.walk.cv:
            if mode not in ("auto", "new", "update"):
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"unknown mode {mode!r}", "mode")
            if self.walk.state == State.NOT_READY or self.walk.plugin is None:
                raise ServiceError(ErrorCode.NO_PLUGIN_AVAILABLE, "no step controller plugin is loaded")
            walking = self.walk.state in WALKING
            if walking and mode == "new":
                raise ServiceError(ErrorCode.BUSY, f"a walk is {self.walk.state.value}; stop it or send an update")
            if not walking and mode == "update":
                raise ServiceError(ErrorCode.INVALID_REQUEST,
                                   f"nothing to update: the state is {self.walk.state.value}", "mode")
            if walking:
                return self._update(plan, reach)
            return self._start(plan, reach)

    def _check_start(self, plan: StepPlan, feet: Feet) -> None:
        if plan.start is None or self.walk.params.start_tolerance < 0:
            return
        params = self.walk.params
        for leg in ("left", "right"):
            want, have = plan.start[leg].pose, feet[leg].pose
            dist = float(np.linalg.norm(want.position - have.position))
            dyaw = abs(float(geo.wrap_angle(want.yaw - have.yaw)))
            if dist > params.start_tolerance or dyaw > params.start_yaw_tolerance:
                raise ServiceError(ErrorCode.INVALID_START,
                                   f"the plan starts with the {leg} foot at ({want.x:.3f}, {want.y:.3f}, {want.z:.3f}) "
                                   f"but the robot's {leg} foot is at ({have.x:.3f}, {have.y:.3f}, {have.z:.3f}) "
                                   f"({dist:.3f} m, {dyaw:.3f} rad away; tolerance {params.start_tolerance} m, "
                                   f"{params.start_yaw_tolerance} rad); plan from {{ns}}/robot/feet",
                                   f"plan/start/{leg}")

    def _start(self, plan: StepPlan, reach: ReachabilityModel | None) -> dict[str, Any]:
        feet = self.walk.plugin.feet() or self.walk.feet
        self._check_start(plan, feet)
        queue = StepQueue(self.walk.params.max_queue)
        indices = queue.load(plan.steps)
        if reach is not None:
            check_steps_reachable(queue.steps(), reach, plan.start if plan.start is not None else feet)
        if self.walk.journal is not None:
            self.walk.journal.start_walk(self.walk.walk_id + 1, plan.to_dict(), feet.to_dict())
        self.walk.queue = queue
        first = indices[0]
        self.walk.walk_id += 1
        self.walk.plan_id = plan.id
        self.walk.last_performed = self.walk.last_sent = self.walk.last_started = first - 1
        self.walk.first_index = first
        self.walk.handed.clear()
        self.walk.sent_versions.clear()
        self.walk.reach = reach
        self.walk.hold = None
        self.walk.hold_stats = HoldStats()
        self.walk.mode = str(plan.data.get("mode", "3d"))
        self.walk.verdicts.clear()
        self.walk.inherit_verdicts(queue.steps(), plan.terrain_version)
        self.walk.requested, self.walk.stopped, self.walk.recovered = None, False, False
        self.walk.error_code, self.walk.message = "", ""
        self.walk.reports.clear()
        self.walk.landings.clear()
        self.walk.navigation = {}
        self.walk.deadline = None
        self.walk.began, self.walk.ended, self.walk.step_began = time.monotonic(), None, None
        self.walk.feet = feet
        self.walk.plugin.start_walk(feet)
        self.walk.emit("walk", {"walk_id": self.walk.walk_id, "steps": self.walk.queue.steps()})
        self.walk.set_state(State.ACTIVE, f"walk {self.walk.walk_id}: {len(indices)} steps {first}..{indices[-1]}")
        return {"accepted": True, "walk_id": self.walk.walk_id, "stitched": False, "first_index": first,
                "last_index": indices[-1], "queue_size": len(self.walk.queue)}

    def _update(self, plan: StepPlan, reach: ReachabilityModel | None) -> dict[str, Any]:
        """Stitch ``plan`` in at the first changeable step, or at the last started one when the plan starts there
        (its steps from the first changeable one on replace the queued ones; a performed pivot is taken where it
        actually landed, so the new steps are moved onto the actual foot, never back onto its plan)."""
        w = self.walk
        fc = w.last_started + 1
        pivot_ok, anchor = fc, None
        if plan.steps and plan.steps[0].index == fc - 1:
            if fc - 1 in w.queue:
                pivot_ok = fc - 1
            else:
                anchor = w.landed_step(fc - 1)
                if anchor is None and fc == w.first_index and w.queue.get(fc) is not None:
                    anchor = Step(index=fc - 1, foot=w.feet[other_leg(w.queue.get(fc).foot.leg)].copy())
                pivot_ok = fc - 1 if anchor is not None else fc
        res = w.queue.stitch(plan.steps, pivot_ok, reach, anchor=anchor)
        if reach is not None:
            w.reach = reach
        moved = float(np.linalg.norm(res.transform.position)) > 1e-4 or abs(res.transform.yaw) > 1e-4
        w.inherit_verdicts([s for s in res.steps if s.index > res.pivot], -1 if moved else plan.terrain_version)
        if plan.id:
            self.walk.plan_id = plan.id
        if self.walk.journal is not None:
            self.walk.journal.update(self.walk.walk_id, [s.to_dict() for s in res.steps if s.index > w.last_performed])
        self.walk.emit("update", {"walk_id": self.walk.walk_id, "steps": self.walk.queue.steps(), "pivot": res.pivot})
        self.walk.publish(f"plan stitched at step {res.pivot}")
        self.walk.cv.notify_all()
        return {"accepted": True, "walk_id": self.walk.walk_id, "stitched": True, "pivot": res.pivot,
                "replaced": res.replaced, "added": res.added, "removed": res.removed,
                "first_index": self.walk.queue.first_index, "last_index": self.walk.queue.last_index,
                "queue_size": len(self.walk.queue)}

    def pause(self) -> dict[str, Any]:
        """Finish the steps in flight, then hold (PAUSED)."""
        with self.walk.cv:
            if self.walk.state == State.ACTIVE:
                self.walk.requested = "pause"
                self.walk.publish("pause requested")
                self.walk.cv.notify_all()
            elif self.walk.state != State.PAUSED:
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"cannot pause in state {self.walk.state.value}")
            return self.walk.ack()

    def resume(self) -> dict[str, Any]:
        """Continue a paused (or recovered) walk, or cancel a pending pause."""
        with self.walk.cv:
            if self.walk.state == State.PAUSED:
                if self.walk.recovered:
                    self.walk.plugin.start_walk(self.walk.feet)
                    self.walk.recovered = False
                self.walk.requested = None
                self.walk.set_state(State.ACTIVE, "resumed")
            elif self.walk.state == State.ACTIVE and self.walk.requested == "pause":
                self.walk.requested = None
                self.walk.publish("pause cancelled")
            elif self.walk.state != State.ACTIVE:
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"nothing to resume in state {self.walk.state.value}")
            self.walk.cv.notify_all()
            return self.walk.ack()

    def stop(self) -> dict[str, Any]:
        """Soft stop: the step in flight finishes, then the walk ends as FINISHED (``stopped``)."""
        with self.walk.cv:
            if self.walk.state == State.ACTIVE:
                self.walk.requested = "stop"
                self.walk.publish("stop requested")
            elif self.walk.state == State.PAUSED:
                self.walk.finish_walk(State.FINISHED, "stopped while paused", stopped=True)
            self.walk.cv.notify_all()
            return self.walk.ack()

    def emergency_stop(self) -> dict[str, Any]:
        """Halt now: the controller drops the step in flight and the walk ends as FAILED."""
        with self.walk.cv:
            if self.walk.state in WALKING:
                try:
                    self.walk.plugin.stop(True)
                finally:
                    self.walk.finish_walk(State.FAILED, "emergency stop", stopped=True, code=ErrorCode.CANCELLED.value)
            self.walk.cv.notify_all()
            return self.walk.ack()

    # ----------------------------------------------------------------- feedback

    def feedback(self) -> Feedback:
        with self.walk.cv:
            return self.walk.feedback()

    def set_navigation(self, progress: dict[str, Any]) -> None:
        """The navigating client's progress (replans, waits, distance to go), repeated in the feedback."""
        with self.walk.cv:
            self.walk.navigation = dict(progress)
            self.walk.publish()

    def feet(self) -> Feet:
        """The robot's current feet (from the controller when it knows them)."""
        with self.walk.cv:
            f = self.walk.plugin.feet() if self.walk.plugin is not None else None
            return (f or self.walk.feet).copy()

    def queued_steps(self) -> list[Step]:
        return self.walk.queue.steps()

    def wait_for(self, predicate: Callable[[Feedback], bool], timeout: float) -> Feedback:
        """Block until ``predicate(feedback)`` holds; TimeoutError otherwise (for tools and tests)."""
        end = time.monotonic() + timeout
        with self.walk.cv:
            while True:
                fb = self.walk.feedback()
                if predicate(fb):
                    return fb
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"condition not met within {timeout} s; last feedback {fb}")
                self.walk.cv.wait(min(left, 0.05))

    def close(self) -> None:
        with self.walk.cv:
            self.walk.closed = True
            self.walk.cv.notify_all()
        self._thread.join(timeout=2.0)
        for t in self._checkers:
            t.join(timeout=2.0)
        if self.walk.plugin is not None:
            self.walk.plugin.close()
        if self.walk.journal is not None:
            self.walk.journal.close()
