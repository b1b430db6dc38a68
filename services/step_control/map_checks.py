"""Queued steps follow the map: on every new terrain version, each queued step not started yet is re-checked with
the planner's own checks (``{ns}/planner/update_plan``, mode ``validity``: ground contact, collision, reachability,
the cost estimators' limits), and the verdicts go to the walk so that the step gate sends no step the current map
rejects (DESIGN section 18).

Step control asks the planner over Zenoh (services never import each other) for a check on the newest version
heard of; a planner whose map is older waits for it (woken by its replica, a quarter of a second at most), the
reply says which map version the planner checked, the verdicts count as of that version, and a check it could
only make on an older map is asked again (the step gate takes a verdict on a version replaced less than
``step_control/map_check_lag`` ago). The checks run on their
own thread, as soon as a version arrives or new steps are queued: the few steps about to be sent first (a short
check keeps up with a map that changes several times a second), on a lane of their own, so that a long check of
the rest of the queue never keeps them waiting.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from common.model.errors import ServiceError
from common.model.messages import Step, StepPlan
from services.step_control.step_gate import Verdict
from services.step_control.walk_feedback import WALKING
from services.step_control.walk_state import WalkState

log = logging.getLogger("footstep.step_control")

#: Most queued steps one check sends (the ones further ahead are checked once these are).
MAX_CHECKED = 24
#: Steps about to be sent (from the first not started) that are checked on their own, before the rest.
FRONT = 3


#: ``check(plan, version) -> (checked version, {index: why invalid})``: the planner's checks of every step of
#: ``plan`` on the newest map it has, ``version`` or an older one while it has not taken ``version`` yet (the
#: verdicts count as of the version checked); ServiceError when they cannot be had.
PlanCheck = Callable[[StepPlan, int], tuple[int, dict[int, str]]]

#: Seconds between checks while the planner's map is older than the newest version step control heard of (the
#: planner waits for that version itself first: only a planner that could not take it in time is asked again).
CATCH_UP_WAIT = 0.02


def planner_check(get: Callable[..., Any], timeout: Callable[[], float]) -> PlanCheck:
    """A PlanCheck asking the planner of the namespace through ``get(suffix, request, timeout)`` (a Service's),
    within ``timeout()`` seconds."""

    def check(plan: StepPlan, version: int) -> tuple[int, dict[int, str]]:
        limit = timeout()
        reply = get("planner/update_plan", {"plan": plan.to_dict(), "modes": ["validity"], "terrain_version": version},
                    limit)
        have = reply.get("terrain_version")
        if have is None:  # a planner that does not say which map it checked
            have = get("planner/status", None, limit).get("terrain_version", -1)
        bad = {int(k): str(v) for k, v in (reply.get("messages") or {}).items() if int(k) >= 0}
        return int(have), bad
    return check


#: The two lanes of checks: the ``FRONT`` steps after the last one started, and every step after those.
LANES = ("front", "rest")


class QueueChecks:
    """Keeps one WalkState's queued steps checked against the newest map version (``run`` is a thread per lane)."""

    def __init__(self, walk: WalkState, check: PlanCheck | None):
        self.walk = walk
        self.check = check

    def note_version(self, map_id: str, version: int) -> None:
        """A terrain update (or heartbeat) told the map's id and version."""
        w = self.walk
        with w.cv:
            if w.terrain is not None and w.terrain == (map_id, version):
                return
            if w.terrain is not None and w.terrain[0] != map_id:
                w.verdicts.clear()  # another map: its versions say nothing of the old one's
                w.versions.clear()
            w.terrain = (map_id, int(version))
            w.versions.hear(int(version))
            w.publish()

    def _job(self, lane: str = "front") -> tuple[int, StepPlan, list[Step]] | None:
        """(version, plan, steps) of the lane's next check, or None when every step of the lane is checked."""
        w = self.walk
        if self.check is None or not w.params.map_check or w.terrain is None or w.state not in WALKING:
            return None
        version = w.terrain[1]
        edge = w.last_started + FRONT
        first = None
        for i in w.queue.indices():
            if i <= w.last_started or (lane == "rest" and i <= edge):
                continue
            if lane == "front" and i > edge:
                break
            v = w.verdicts.get(i)
            step = w.queue.get(i)
            if step is not None and (v is None or not v.holds_for(step, version)):
                first = i
                break
        if first is None:
            return None
        last = edge if lane == "front" else first + MAX_CHECKED - 1
        steps = [s for s in (w.queue.get(i) for i in range(first, last + 1)) if s is not None]
        plan = StepPlan(id=f"step-control-check-{w.walk_id}", start=w.stance_before(first), steps=steps,
                        data={"mode": w.mode})
        return version, plan, steps

    def run(self, stopping: Callable[[], bool], lane: str = "front") -> None:
        """Check whatever the lane has that needs it, until ``stopping()``; a check that fails is retried and said
        in the feedback."""
        w = self.walk
        while not stopping():
            with w.cv:
                job = self._job(lane)
                if job is None:
                    w.cv.wait(0.2)
                    continue
            version, plan, steps = job
            t0 = time.monotonic()
            try:
                checked, bad = self.check(plan, version)
            except Exception as e:  # no planner, a timeout: the steps stay unchecked (held), the reason is told
                msg = e.message if isinstance(e, ServiceError) else f"{type(e).__name__}: {e}"
                with w.cv:
                    if w.check_error != msg:
                        w.check_error = msg
                        w.publish(f"the check of the queued steps against map version {version} failed: {msg}")
                time.sleep(0.2)
                continue
            with w.cv:
                w.check_error = ""
                w.check_ms = 1000.0 * (time.monotonic() - t0)
                rejected, cleared = [], False
                for s in steps:
                    old = w.verdicts.get(s.index)
                    if old is not None and old.holds_for(s, checked + 1):
                        continue  # the other lane has it on a newer map
                    if w.queue.get(s.index) is not None and w.queue.get(s.index).to_dict() == s.to_dict():
                        w.verdicts[s.index] = Verdict(checked, s.index not in bad, bad.get(s.index, ""), s.to_dict())
                        if s.index in bad:
                            rejected.append(s.index)
                        cleared |= old is not None and not old.ok and s.index not in bad
                if rejected or cleared or checked >= version:
                    w.publish(f"map version {checked} rejects queued step{'s' if len(rejected) > 1 else ''} "
                              f"{', '.join(map(str, rejected))}" if rejected else None)
                else:  # a check on a map the planner had not brought up to date yet: the gate may take it
                    w.cv.notify_all()
            if checked < version:  # the planner has not taken the newest version yet: ask again shortly
                time.sleep(CATCH_UP_WAIT)
