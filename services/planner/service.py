"""The planner service: a thin Zenoh shell around ``Planner``, with a request queue, feedback and operator edits.

One plan runs at a time on a worker thread; up to ``queue_size`` more wait, beyond that a request gets BUSY.
A param-set message for the ``planner`` role is applied between requests: a running plan finishes with the
plugins it started with, the next one uses the new set.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import logging
import queue
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest, StepPlanResult
from common.pluginlib.config import parameter_sets
from common.pluginlib.params import ParameterSet
from common.runtime.heap import HeapTrims
from common.runtime.replies import Responder
from common.runtime.service import Service
from common.walking.step_timing import TimingLimits
from services.planner import plan_checks, replan, route
from services.planner.planner import Planner
from services.planner.rerun_view import PlannerView
from services.planner.set_loader import SetLoader
from services.planner.verdicts import goal_check

log = logging.getLogger("footstep.planner")


@dataclass
class Job:
    """A queued plan request and who to answer."""

    request: StepPlanRequest
    responder: Responder
    cancel: threading.Event = field(default_factory=threading.Event)
    received: float = field(default_factory=time.monotonic)
    segment: replan.Segment | None = None
    base_plan: StepPlan | None = None


#: The least search time a request gets after waiting for its parameter set (it may then find no plan).
MIN_SEARCH_TIME = 0.05
#: A set whose last load here took at most this long is swapped in between two requests, not in the background.
QUICK_LOAD = 5.0
#: Seconds before a request's budget ends at which a wait for its parameter set gives up, to answer in time.
ANSWER_MARGIN = 0.2
#: Longest a plan check waits for the map version it asks for (then it checks on the newest map there is).
VERSION_WAIT = 0.25


def hang_limit(max_planning_time: float) -> float:
    """How long one plan request may hold the worker before it counts as hung: its budget three times over (a
    terrain wait, loading a parameter set and building the result come on top of the search) plus a minute."""
    budget = max_planning_time if max_planning_time > 0 else 10.0
    return 60.0 + 3.0 * budget


class PlannerService:
    """Serves ``{ns}/planner/...``; keeps a terrain replica and the robot's current feet."""

    def __init__(self, args: argparse.Namespace):
        self.svc = Service("planner", args)
        self.queue_size = int(getattr(args, "queue_size", 4))
        self.feedback_rate = float(getattr(args, "feedback_rate", 10.0))
        self.replica = self._make_replica()  # first, so its first sync overlaps loading the plugin set
        self.planner = Planner()
        self.loader = SetLoader(Planner, self.planner.cache_dir)
        self._params_lock = threading.Lock()
        self._pending_params: ParameterSet | None = None
        self.params = self._initial_params(getattr(args, "params", "default"))
        self.planner.load(self.params)
        self.loader.mark_ready(self.params)
        self.svc.running_set("planner", self.params)
        self._jobs: queue.Queue[Job] = queue.Queue(maxsize=self.queue_size)
        self._current: Job | None = None
        self._queued: collections.OrderedDict[str, Job] = collections.OrderedDict()
        self._jobs_lock = threading.Lock()
        self.heap = HeapTrims()
        self.current_feet: Feet | None = None
        self.view = PlannerView(self.svc.rr)
        self.svc.subscribe("robot/feet", self._on_feet)
        self.svc.on_param_set("planner", self._on_param_set)
        self.svc.queryable("planner/plan", self.on_plan, schema="step_plan_request", deferred=True)
        self.svc.queryable("planner/replan", self.on_replan, schema="planner_replan", deferred=True)
        self.svc.queryable("planner/cancel", self.on_cancel, schema="planner_cancel")
        self.svc.queryable("planner/edit_step", self.heap.marking(self.on_edit_step), schema="planner_edit_step", concurrent=True)
        self.svc.queryable("planner/update_plan", self.heap.marking(self.on_update_plan), schema="planner_update_plan", concurrent=True)
        self.svc.queryable("planner/stitch", self.heap.marking(self.on_stitch), schema="planner_stitch", concurrent=True)
        self.svc.queryable("planner/check_goal", self.heap.marking(self.on_check_goal), schema="planner_check_goal", concurrent=True)
        self.svc.queryable("planner/body_path", self.heap.marking(self.on_body_path), schema="body_path_request", concurrent=True)
        self.svc.queryable("planner/status", self.on_status)
        self._worker = self.svc.worker("planner-worker", self._work)
        follower = getattr(self.replica, "_thread", None)
        if follower is not None:
            self.svc.supervisor.watch("terrain-replica", follower)

    # -- state kept from other services -----------------------------------------------------------------------

    def _initial_params(self, name: str) -> ParameterSet:
        sets = parameter_sets()
        if name not in sets:
            raise SystemExit(f"planner: no parameter set {name!r} in config/params (known: {', '.join(sorted(sets))})")
        return sets[name]

    def _make_replica(self) -> Any:
        try:
            from common.terrain.terrain_replica import TerrainReplica
        except ImportError:
            return None
        return TerrainReplica(self.svc.session, self.svc.ns, remember=True)

    @contextlib.contextmanager
    def terrain(self) -> Iterator[Any]:
        """The latest terrain map while the ``with`` block runs (None before the first one): the replica's own map,
        leased without a copy (``TerrainReplica.lease``: an update meanwhile goes into a copy), since requests
        only read it and a whole copy costs 30-50 ms."""
        if self.replica is None:
            yield None
            return
        with self.replica.lease() as m:
            yield m

    def _on_feet(self, obj: Any) -> None:
        try:
            self.current_feet = Feet.from_dict(obj)
        except (KeyError, TypeError, ValueError):
            log.warning("ignored malformed robot/feet message")

    def _on_param_set(self, ps: ParameterSet) -> None:
        with self._params_lock:
            old, self._pending_params = self._pending_params, ps
        if old is not None and (old.name, old.revision) != (ps.name, ps.revision):
            self.svc.report_applied("planner", old, False, f"superseded by {ps.name} revision {ps.revision} "
                                                           f"before it was loaded")
        if self._current is None and self._jobs.empty():
            self._apply_pending_params()

    def _apply_pending_params(self) -> None:
        """Swap to the set of the last param-set message before the next request. A set whose load is slow here
        (its step tables not built: half a minute) loads in the background first, requests going on with the
        running set meanwhile, and is swapped (and reported applied) once it is ready."""
        with self._params_lock:
            ps = self._pending_params
            if ps is None:
                return
            if not self.loader.ready(ps) and self.loader.estimate(ps) > QUICK_LOAD:
                load = self.loader.start(ps, retry_failed=False)
                if not load.done.is_set():
                    return
            self._pending_params = None
        try:
            report = self.planner.load(ps)
            self.params = ps
            self.loader.mark_ready(ps)
            log.info("planner: loaded parameter set %s (revision %d, plugin set %s): created %s, kept %s",
                     ps.name, ps.revision, ps.plugin_set, report.created, report.kept)
            self.view.text(f"parameter set {ps.name} r{ps.revision} (plugin set {ps.plugin_set})")
        except Exception as e:
            self.svc.report_applied("planner", ps, False, f"{type(e).__name__}: {e}")
            try:
                self.planner.load(self.params)
            except Exception:
                log.exception("planner: could not go back to parameter set %s", self.params.name)
            return
        self.svc.report_applied("planner", ps, True)

    # -- planning ---------------------------------------------------------------------------------------------

    def on_plan(self, req: dict[str, Any], responder: Responder) -> None:
        request = StepPlanRequest.from_dict(req)
        if not request.id:
            request.id = uuid.uuid4().hex[:12]
        if request.parameter_set and request.parameter_set not in (self.params.name, ""):
            sets = parameter_sets()
            if request.parameter_set not in sets:
                raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"unknown parameter set {request.parameter_set!r}",
                                   "/parameter_set")
        self._enqueue(Job(request, responder))

    def on_replan(self, req: dict[str, Any], responder: Responder) -> None:
        """Replan from and/or to a step of a plan; the steps outside that range (locked ones too) stay."""
        plan = StepPlan.from_dict(req["plan"])
        goal = req.get("goal")
        goal_obj = (Feet.from_dict(goal) if "left" in goal else Pose.from_dict(goal)) if goal else None
        seg = replan.segment(plan, req.get("from_index"), req.get("to_index"), goal_obj)
        request = StepPlanRequest(goal=seg.goal, start=seg.start, id=str(req.get("id") or uuid.uuid4().hex[:12]),
                                  start_foot=seg.first_leg, mode=str(req.get("mode", "3d")),
                                  max_planning_time=float(req.get("max_planning_time", 1.0)))
        self._enqueue(Job(request, responder, segment=seg, base_plan=plan))

    def _enqueue(self, job: Job) -> None:
        request = job.request
        with self._jobs_lock:
            try:
                self._jobs.put_nowait(job)
            except queue.Full:
                raise ServiceError(ErrorCode.BUSY, f"{self.queue_size} requests are already waiting; retry later") from None
            self._queued[request.id] = job

    def _work(self) -> None:
        while not self.svc.stopping:
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                self._apply_pending_params()
                if self.heap.pending:  # what the concurrent requests freed since
                    self.heap.release()
                continue
            with self._jobs_lock:
                self._queued.pop(job.request.id, None)
                self._current = job
            try:
                if job.cancel.is_set():
                    job.responder.error(ServiceError(ErrorCode.CANCELLED, f"request {job.request.id} was cancelled"))
                    continue
                self._apply_pending_params()
                with self.svc.busy("planner-worker", hang_limit(job.request.max_planning_time),
                                   f"plan request {job.request.id!r}"):
                    self._run(job)
            except Exception as e:  # the worker must survive anything a request does
                self.svc.faults.record("planner/plan", e)
                job.responder.error(ServiceError(ErrorCode.INTERNAL, f"{type(e).__name__}: {e}"))
            finally:
                with self._jobs_lock:
                    self._current = None
            if self._jobs.empty():  # after the reply, and never between two waiting requests
                self.heap.release()

    def _run(self, job: Job) -> None:
        """Plan one request with its parameter set (loaded for it, the active one restored after the reply)."""
        req = job.request
        params_for_request = self.params
        if req.parameter_set and req.parameter_set != self.params.name:
            params_for_request = parameter_sets()[req.parameter_set]
            if not self._wait_for_set(job, params_for_request):
                return
            t0 = time.monotonic()
            self.planner.load(params_for_request)
            if req.max_planning_time > 0:  # loading it counts against the request's budget
                req.max_planning_time = max(req.max_planning_time - (time.monotonic() - t0), MIN_SEARCH_TIME)
        try:
            waited = self._wait_for_first_map(job, params_for_request)
            with self.terrain() as terrain:
                self._plan_on(job, params_for_request, terrain, waited)
        finally:
            if params_for_request is not self.params:
                self.planner.load(self.params)

    def _wait_for_set(self, job: Job, ps: ParameterSet) -> bool:
        """Whether ``ps`` is ready to plan with. A set not loaded yet loads in the background (into the shared step
        table cache), the feedback saying what the request waits for and how long, for at most its budget: True
        when it loaded in time (the search gets what is left), else False, answered BUSY (or the load's error)."""
        if self.loader.ready(ps):
            return True
        req = job.request
        budget = req.max_planning_time if req.max_planning_time > 0 else ps.get_float("search/max_planning_time", 2.0)
        t0 = time.monotonic()
        deadline = t0 + budget - ANSWER_MARGIN
        load = self.loader.start(ps)
        estimate = self.loader.estimate(ps)
        what = "building step tables" if estimate > 5.0 else "reading its step tables"
        said = -1.0
        while not load.done.is_set() and not job.cancel.is_set() and not self.svc.stopping:
            now = time.monotonic()
            if now - said >= 1.0:
                left = max(estimate - load.elapsed(), 1.0)
                self.svc.publish("planner/feedback", {
                    "id": req.id, "elapsed": now - t0, "message": f"loading {ps.name}: {what}, about {left:.0f} s",
                    "loading": {"parameter_set": ps.name, "what": what, "elapsed_s": round(load.elapsed(), 2),
                                "estimate_s": round(estimate, 1)}}, json_twin=True)
                said = now
            if now >= deadline:
                break
            load.done.wait(min(0.1, max(deadline - now, 0.0)))
        if load.done.is_set() and load.error is None:
            if req.max_planning_time > 0:
                req.max_planning_time = max(budget - (time.monotonic() - t0), MIN_SEARCH_TIME)
            return True
        if job.cancel.is_set():
            err = ServiceError(ErrorCode.CANCELLED, f"request {req.id} was cancelled while {ps.name} was loading")
            extra = None
        elif load.error is not None:
            err = ServiceError(ErrorCode.INVALID_PARAMETERS, f"parameter set {ps.name} could not be loaded: "
                                                             f"{load.error}", "/parameter_set")
            extra = None
        else:
            retry = max(estimate - load.elapsed(), 1.0)
            err = ServiceError(ErrorCode.BUSY, f"parameter set {ps.name} is loading ({what}, {load.elapsed():.0f} s "
                                               f"so far, about {retry:.0f} s to go); retry after {retry:.0f} s",
                               "/parameter_set")
            extra = {"retry_after": round(retry, 1)}
        job.responder.error(err, extra)
        self.svc.publish("planner/feedback", {"id": req.id, "done": True, "ok": False, "status": err.code.value,
                                              "stats": {"set_wait": time.monotonic() - t0}}, json_twin=True)
        return False

    def _plan_on(self, job: Job, params_for_request: ParameterSet, terrain: Any, waited: float) -> None:
        """Plan ``job`` on ``terrain`` (held for the whole request) and answer it."""
        req = job.request
        start = req.start or self.current_feet
        if terrain is None and req.mode == "3d":
            err = ServiceError(ErrorCode.CANCELLED, f"request {req.id} was cancelled while waiting for the terrain "
                               "map") if job.cancel.is_set() else ServiceError(
                ErrorCode.INVALID_TERRAIN_MODEL, f"the planner has no terrain map yet (waited {waited:.2f} s for the "
                "terrain service's first snapshot); retry shortly, or plan in 2d mode")
            job.responder.error(err)
            self.svc.publish("planner/feedback", {"id": req.id, "done": True, "ok": False, "status": err.code.value,
                                                  "stats": {"terrain_wait": waited}}, json_twin=True)
            return
        last_feedback = [0.0]
        period = 1.0 / self.feedback_rate if self.feedback_rate > 0 else 0.1

        def on_progress(p: dict[str, Any]) -> None:
            now = time.monotonic()
            if now - last_feedback[0] < period:
                return
            last_feedback[0] = now
            self.svc.publish("planner/feedback", {"id": req.id, **p}, json_twin=True)
            self.view.progress(p, req.id, terrain)

        def on_solution(plan: StepPlan, info: dict[str, Any]) -> None:
            self.svc.publish("planner/feedback", {"id": req.id, "plan": plan.to_dict(), **info}, json_twin=True)

        t0 = time.monotonic()
        result: StepPlanResult = self.planner.plan(req, terrain, start=start, cancel=job.cancel,
                                                   on_progress=on_progress, on_solution=on_solution)
        service_time = time.monotonic() - t0 + waited
        result.stats["service_time"] = service_time
        result.stats["queue_time"] = t0 - waited - job.received
        result.stats["terrain_wait"] = waited
        if result.plan is not None:
            result.plan.id = req.id
            result.plan.parameter_set = params_for_request.name
            result.plan.parameter_revision = params_for_request.revision
            if terrain is not None:
                result.plan.terrain_version = int(getattr(terrain, "version", -1))
            self.view.plan(result.plan, result.stats, params_for_request)
        if result.ok and job.segment is not None and result.plan is not None:
            try:
                merged = replan.merge(job.base_plan, job.segment, result.plan.steps,
                                      TimingLimits.from_params(params_for_request))
            except ServiceError as e:
                job.responder.error(e)
                return
            merged.terrain_version = result.plan.terrain_version
            merged.parameter_set, merged.parameter_revision = result.plan.parameter_set, result.plan.parameter_revision
            out = result.to_dict()
            out["plan"] = merged.to_dict()
            out["replaced"] = job.segment.replaced
            job.responder.reply(out)
        elif result.ok:
            job.responder.reply(result.to_dict())
        else:
            job.responder.error(ServiceError(result.status, result.message), {"result": result.to_dict()})
        self.svc.publish("planner/feedback", {"id": req.id, "done": True, "ok": result.ok,
                                              "status": result.status.value if result.status else None,
                                              "stats": result.stats}, json_twin=True)

    def _wait_for_first_map(self, job: Job, params: ParameterSet) -> float:
        """The seconds a request waited for the planner's first map: a 3D request before the replica's first sync
        waits up to half its budget for the snapshot (no plan on an empty map, no overrun), the search gets the rest.
        """
        req = job.request
        if req.mode != "3d" or self.replica is None or self.replica.version >= 0:
            return 0.0
        budget = req.max_planning_time if req.max_planning_time > 0 else params.get_float(
            "search/max_planning_time", 2.0)
        t0 = time.monotonic()
        deadline = t0 + 0.5 * budget
        while not job.cancel.is_set() and not self.svc.stopping:
            left = deadline - time.monotonic()
            if left <= 0 or self.replica.wait_for_map(min(left, 0.05)):
                break
        waited = time.monotonic() - t0
        if self.replica.version >= 0:
            req.max_planning_time = max(budget - waited, 1e-3)
            log.info("planner: request %s waited %.2f s for the first terrain map", req.id, waited)
        return waited

    def on_cancel(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        rid = req["id"]
        with self._jobs_lock:
            if self._current is not None and self._current.request.id == rid:
                self._current.cancel.set()
                return {"id": rid, "cancelled": True, "was": "running"}
            job = self._queued.get(rid)
            if job is not None:
                job.cancel.set()
                return {"id": rid, "cancelled": True, "was": "queued"}
        raise ServiceError(ErrorCode.NOT_FOUND, f"no running or queued request with id {rid!r}", "/id")

    def on_check_goal(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        """The goal checks of a plan request for each candidate goal (beside a running plan: no queue)."""
        with self.terrain() as terrain:
            return goal_check.check_goal_reply(req, self.planner, terrain, self.current_feet, self.params.name)

    def on_body_path(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        """A body path (beside a running plan, no queue); the latest one is also published and drawn."""
        with self.terrain() as terrain:
            out = route.body_path_reply(req, self.planner, terrain, self.current_feet, self.params)
        self.svc.publish("planner/body_path/result", out)
        self.view.body_path(out)
        return out

    def on_status(self, _req: Any, _q: Any) -> dict[str, Any]:
        with self._jobs_lock:
            cur = self._current.request.id if self._current else None
            queued = list(self._queued)
        return {"running": cur, "queued": queued, "parameter_set": self.params.name,
                "parameter_revision": self.params.revision, "plugin_set": self.params.plugin_set,
                "plugins": self.planner.describe(),
                "terrain_version": self.replica.version if self.replica is not None else -1,
                "heap": self.heap.to_dict(),
                "health": self.svc.health()}

    # -- operator interaction ---------------------------------------------------------------------------------

    def on_edit_step(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        with self.terrain() as terrain:
            res = plan_checks.edit_step_reply(req, terrain, self.params, self.planner)
        self.view.plan(res["plan"] if isinstance(res["plan"], StepPlan) else StepPlan.from_dict(res["plan"]), {})
        return res

    def on_update_plan(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        """The plan re-checked; a check that asks for a map version the replica has not taken yet (step control's
        checks of the queued steps) waits for it, woken by the replica, rather than being asked again and again."""
        want = req.get("terrain_version")
        if want is not None and self.replica is not None:
            self.replica.wait_for_version(int(want), VERSION_WAIT)
        with self.terrain() as terrain:
            return plan_checks.update_plan_reply(req, terrain, self.params, self.planner)

    def on_stitch(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        return plan_checks.stitch_reply(req, self.params)

    def run(self) -> None:
        try:
            self.svc.run()
        finally:
            if self.replica is not None and hasattr(self.replica, "close"):
                self.replica.close()
