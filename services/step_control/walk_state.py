"""The state of the executor's walk, shared under one lock by the request side and the worker thread, and the
transitions that publish it: feedback, state changes, the end of a walk and recovery from the journal."""
from __future__ import annotations

import collections
import threading
import time
from typing import Any

from common.model.messages import Feet, Foot, Pose, Step
from common.walking.reachability import ReachabilityModel
from common.walking.step_queue import StepQueue
from common.walking.stitching import StitchError
from services.step_control.controller_plugins import StepControllerPlugin
from services.step_control.executor_params import ExecutorParams
from services.step_control.journal import Journal
from services.step_control.landings import NOT_YET, PLANNED_ONLY, REPORTED, Landing
from services.step_control.map_versions import MapVersions
from services.step_control.step_gate import Hold, HoldStats, Verdict
from services.step_control.walk_feedback import (
    MAX_LANDINGS,
    MAX_STEP_STATUS,
    WALKING,
    EventListener,
    Feedback,
    State,
)


def standing_feet(separation: float = 0.22) -> Feet:
    """Feet side by side at the origin facing +x (where a simulated robot starts)."""
    return Feet.from_pose(Pose(), separation)


class WalkState:
    """One walk's progress (the queue, the indices sent, started and performed, the hold, the feet) and the
    executor's state; the caller holds ``cv`` around every use.

    ``last_started`` is the last step the controller started (a controller that cannot have a step replaced
    starts it when it is sent), ``handed`` the steps sent ahead and not started (replaceable), ``last_sent`` the
    highest of both; ``first_changeable`` is ``last_started + 1``."""

    def __init__(self, params: ExecutorParams, journal: Journal | None, feet: Feet, listener: EventListener | None):
        self.params = params
        self.journal = journal
        self.listener = listener
        self.cv = threading.Condition(threading.RLock())
        self.queue = StepQueue(self.params.max_queue)
        self.plugin: StepControllerPlugin | None = None
        self.state = State.NOT_READY
        self.feet = feet
        self.walk_id = 0
        self.plan_id = ""
        self.last_performed = -1
        self.last_sent = -1
        self.last_started = -1
        self.first_index = 0
        self.handed: dict[int, Step] = {}
        self.sent_versions: dict[int, Step] = {}
        self.reach: ReachabilityModel | None = None
        self.hold: Hold | None = None
        self.hold_stats = HoldStats()
        self.mode = "3d"
        self.terrain: tuple[str, int] | None = None  # (map id, version) of the newest terrain update seen
        self.versions = MapVersions()  # when each version of that map was first heard
        self.verdicts: dict[int, Verdict] = {}
        self.checks_available = False  # a map check thread runs (the service's; none in a bare executor)
        self.check_error = ""
        self.check_ms = 0.0
        self.requested: str | None = None
        self.stopped = False
        self.recovered = False
        self.error_code = ""
        self.message = ""
        self.seq = 0
        self.deadline: float | None = None
        self.reports: dict[int, tuple[bool, str, Foot | None]] = {}
        self.landings: collections.deque[Landing] = collections.deque(maxlen=MAX_LANDINGS)
        self.landed_reported: bool | None = None  # whether the latest performed step came with its landed pose
        self.navigation: dict[str, Any] = {}
        self.closed = False
        self.began: float | None = None  # monotonic times: the walk's start and end, the in-flight step's start
        self.ended: float | None = None
        self.step_began: float | None = None

    def ack(self) -> dict[str, Any]:
        """A request's answer: accepted, with the state and the feedback."""
        return {"accepted": True, "state": self.state.value, "feedback": self.feedback().to_dict()}

    def feedback(self) -> Feedback:
        """The feedback as it stands now."""
        q = self.queue
        return Feedback(seq=self.seq, state=self.state.value, walk_id=self.walk_id, plan_id=self.plan_id,
                        last_performed=self.last_performed,
                        currently_executing=self.last_performed + 1 if self.last_started > self.last_performed
                        else self.last_performed,
                        first_changeable=self.last_started + 1, queue_size=len(q),
                        queue_first=q.first_index if q.first_index is not None else -1,
                        queue_last=q.last_index if q.last_index is not None else -1,
                        pause_requested=self.requested == "pause", stop_requested=self.requested == "stop",
                        stopped=self.stopped, recovered=self.recovered, error_code=self.error_code,
                        message=self.message, controller=self.plugin.name if self.plugin else "",
                        stamp=time.time(), steps=self._step_status(), navigation=dict(self.navigation),
                        landed_poses=self.landed_poses(), landings=[r.to_dict() for r in self.landings],
                        hold=self.hold.to_dict() if self.hold is not None else None,
                        holds=self.hold_stats.to_dict(),
                        terrain_version=self.terrain[1] if self.terrain is not None else -1,
                        invalid_steps=self.invalid_steps(), timing=self.timing())

    def timing(self) -> dict[str, float]:
        """Seconds walked, still to go (the queued steps as the controller takes them, less what the step in flight
        has done) and their sum, the estimated time to the goal; empty before the first walk."""
        if self.began is None or self.plugin is None:
            return {}
        now = time.monotonic()
        left = 0.0
        if self.ended is None and self.state in WALKING:
            left = self.queue.total(self.plugin.expected_duration)
            flying = self.queue.get(self.last_performed + 1) if self.in_flight() else None
            if flying is not None and self.step_began is not None:
                left -= min(now - self.step_began, self.plugin.expected_duration(flying))
        elapsed = (self.ended if self.ended is not None else now) - self.began
        left = max(left, 0.0)
        return {"elapsed_s": elapsed, "remaining_s": left, "estimated_total_s": elapsed + left,
                "eta": time.time() + left}

    def invalid_steps(self) -> list[dict[str, Any]]:
        """The queued steps not started that the newest check rejects, with why."""
        out = []
        for i in sorted(self.verdicts):
            v = self.verdicts[i]
            step = self.queue.get(i) if i > self.last_started else None
            if step is not None and not v.ok and v.key == step.to_dict():
                out.append({"index": i, "reason": v.reason, "version": v.version})
        return out[:MAX_STEP_STATUS]

    def inherit_verdicts(self, steps: list[Step], terrain_version: int) -> None:
        """Steps the planner just planned on map ``terrain_version`` passed its checks there: a verdict on that
        version (the gate takes it while that map is recent enough; a newer version is checked as ever)."""
        for s in steps:
            self.verdicts.pop(s.index, None)
        if terrain_version < 0:
            return
        for s in steps:
            self.verdicts[s.index] = Verdict(terrain_version, True, "", s.to_dict())

    def verdict_age(self, verdict: Verdict) -> float:
        """Seconds since the map ``verdict`` was made on was replaced by a newer version (0: it is the newest)."""
        if self.terrain is None or verdict.version >= self.terrain[1]:
            return 0.0
        return self.versions.replaced_s(verdict.version)

    def in_flight(self) -> bool:
        """A step was sent and not performed yet (started, or handed ahead)."""
        return self.last_sent > self.last_performed

    def stance_before(self, index: int) -> Feet:
        """Both feet just before step ``index`` swings: each leg's latest step before it that is not performed yet
        (planned), else the robot's actual foot."""
        out = {}
        for leg in ("left", "right"):
            foot = self.feet[leg]
            for i in range(index - 1, self.last_performed, -1):
                s = self.queue.get(i)
                if s is not None and s.foot.leg == leg:
                    foot = s.foot
                    break
            out[leg] = foot
        return Feet(out["left"], out["right"])

    def landed_step(self, index: int) -> Step | None:
        """Performed step ``index`` as it actually landed (None when it is not among the latest landings)."""
        for rec in self.landings:
            if rec.index == index:
                return Step(index=index, foot=rec.actual.copy())
        return None

    def start_hold(self, index: int, kind: str, reason: str) -> None:
        """Hold the queue before step ``index``; a hold at the same step keeps its start and takes the new reason."""
        if self.hold is not None and self.hold.index == index:
            if (self.hold.kind, self.hold.reason) != (kind, reason):
                self.hold.kind, self.hold.reason = kind, reason
                self.publish(f"holding before step {index}: {reason}")
            return
        self.end_hold()
        self.hold = Hold(index, kind, reason)
        self.emit("hold", {"hold": self.hold.to_dict()})
        self.publish(f"holding before step {index}: {reason}")

    def end_hold(self) -> None:
        """The hold (if any) is over: count how long it lasted."""
        if self.hold is not None:
            self.hold_stats.add(self.hold.age())
            self.hold = None

    def landed_poses(self) -> str:
        """Whether ``feet`` (and ``robot/feet``) are where the feet landed, as the controller measured them."""
        if self.landed_reported is None:
            return NOT_YET
        return REPORTED if self.landed_reported else PLANNED_ONLY

    def land(self, landing: Landing) -> None:
        """Step ``landing.index`` was performed: its foot is where it actually landed."""
        self.landings.append(landing)
        self.landed_reported = landing.reported
        foot = landing.actual
        self.feet = Feet(foot.copy() if foot.leg == "left" else self.feet.left,
                         foot.copy() if foot.leg == "right" else self.feet.right)

    def _step_status(self) -> list[dict[str, Any]]:
        out = []
        for i in self.queue.indices()[:MAX_STEP_STATUS]:
            if i <= self.last_sent and (i <= self.last_started or i in self.handed):
                status = "executing" if i == self.last_performed + 1 and i <= self.last_started else "sent"
            else:
                status = "queued"
            out.append({"index": i, "status": status})
        return out

    def emit(self, kind: str, data: dict[str, Any]) -> None:
        """Tell the listener (logging, publishing) of an event; a listener that raises is ignored."""
        if self.listener is not None:
            try:
                self.listener(kind, data)
            except Exception:  # an observer (logging, publishing) must never break execution
                pass

    def publish(self, message: str | None = None) -> None:
        """Publish new feedback (with ``message`` as its message, if given) and wake the waiters."""
        if message is not None:
            self.message = message
        self.seq += 1
        self.emit("feedback", {"feedback": self.feedback()})
        self.cv.notify_all()

    def set_state(self, state: State, message: str) -> None:
        """Enter ``state`` and publish it."""
        self.state = state
        self.emit("state", {"state": state.value, "message": message})
        self.publish(message)

    def finish_walk(self, state: State, message: str, stopped: bool = False, code: str = "") -> None:
        """End the walk in ``state`` (FINISHED or FAILED), journal the end and publish it."""
        self.end_hold()
        self.handed.clear()
        self.requested, self.stopped, self.recovered = None, stopped, False
        self.error_code = code
        self.deadline = None
        self.ended = time.monotonic()
        if self.journal is not None:
            self.journal.end(self.walk_id, state.value, message)
        self.set_state(state, message)

    def recover(self, journal: Journal) -> None:
        """Take up the journal's last walk after a restart: an unfinished one comes back as PAUSED and ``recovered``."""
        rec = journal.recover()
        if rec is None:
            return
        if rec.feet:
            try:
                self.feet = Feet.from_dict(rec.feet)
            except (KeyError, ValueError, TypeError):
                pass
        self.walk_id = rec.walk_id
        self.plan_id = str(rec.plan.get("id", ""))
        self.last_performed = self.last_sent = self.last_started = rec.last_performed
        self.first_index = int(rec.steps[0]["index"]) if rec.steps else rec.last_performed + 1
        if rec.ended:
            self.message = f"last walk {rec.walk_id} ended {rec.end_state} after step {rec.last_performed}"
            return
        remaining = [Step.from_dict(s) for s in rec.remaining()]
        if not remaining:
            self.message = f"recovered walk {rec.walk_id}: every step was performed"
            return
        try:
            self.queue.load(remaining)
        except StitchError:
            return
        self.recovered = True
        self.requested = None
        self.began, self.ended = time.monotonic(), None
        self.message = (f"recovered walk {rec.walk_id} after a restart: last performed step {rec.last_performed}, "
                        f"{len(remaining)} steps left; send resume to continue")
