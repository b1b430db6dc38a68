"""The Planner facade: loads a plugin set, validates a request, runs ARA* over the footstep environment, builds the plan.

The request's path: validate it, place start and goal feet (placement/), prepare the plugins and the
environment (search/environment.py), run the compiled search where ``fused_model`` can express the plugins
and the Python search otherwise (search/), then turn the state path into a StepPlan with its post-processing
and robot data. Why a plan failed comes from failure_reasons.
"""
from __future__ import annotations

import copy
import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, Step, StepPlan, StepPlanRequest, StepPlanResult
from common.pluginlib.config import plugin_set
from common.pluginlib.params import ParameterError, ParameterSet
from common.pluginlib.plugins import LoadReport, PluginDatabase, PluginError, PluginManager
from common.walking.step_timing import TimingLimits, time_plan
from services.planner import route
from services.planner.core.plugin_types import (
    HeuristicPlugin,
    OccupancyGrid,
    PlanningContext,
    PlanningFailure,
    Robot,
)
from services.planner.core.state import LEG_NAMES, FootPose, Lattice, StepBatch, leg_index, other
from services.planner.heuristic.cost_bound import combined as combined_cost_bound
from services.planner.heuristic.step_table import StepSet, default_cache_dir
from services.planner.placement.contact_areas import fill_support_polygons
from services.planner.placement.feet_poses import feet_from_pose, first_moving_foot
from services.planner.placement.store import (
    ContactLimits,
    PlacementStore,
    check_start,
    foot_pose,
    place_goal,
    to_foot,
)
from services.planner.plugins import register_defaults
from services.planner.plugins.reachability import ReachabilityPolygon
from services.planner.search import warm_up
from services.planner.search.ara_star import ARAStar, SearchLimits
from services.planner.search.environment import FootstepEnvironment, PluginSnapshot, occupancy_grids
from services.planner.search.fused import FusedSearch
from services.planner.search.fused_model import fused_model, why_not
from services.planner.verdicts import failure_reasons

log = logging.getLogger("footstep.planner")

#: Metres round the footholds of a plan check that its lattice covers, a cell (the plugins pad what they read themselves:
#: a sole's or a body box's reach round the centres on the lattice).
CHECK_MARGIN = 0.02


def _failure(code: ErrorCode, message: str, stats: dict[str, Any] | None = None,
             plan: StepPlan | None = None) -> StepPlanResult:
    return StepPlanResult(plan=plan, status=code, message=message, stats=stats or {})


class Planner:
    """Footstep planning with the plugins of the loaded parameter set's plugin set."""

    def __init__(self, db: PluginDatabase | None = None, cache_dir: Path | None = None):
        self.db = register_defaults(db or PluginDatabase())
        self.cache_dir = cache_dir if cache_dir is not None else default_cache_dir()
        self.manager = PluginManager(self.db)
        self.params: ParameterSet | None = None
        self._snapshot: PluginSnapshot | None = None
        self._plan_lock = threading.Lock()
        self.placements = PlacementStore()  # kept across requests (only by plan(), which holds the lock)

    def load(self, params: ParameterSet) -> LoadReport:
        """Activate ``params`` and its plugin set (only changed plugins are re-created); all or nothing."""
        descs = plugin_set(params.plugin_set, self.db)
        trial = PluginManager(self.db, self.manager.global_params)
        trial._plugins, trial._descriptions = dict(self.manager._plugins), dict(self.manager._descriptions)
        report = trial.load_set(descs, params.plugin_set, params)
        snap = PluginSnapshot.of(trial)
        if snap.missing():
            raise PluginError(f"plugin set {params.plugin_set!r} has no {', '.join(snap.missing())}")
        for plug in snap.all():
            try:
                copy.copy(plug).configure(params)
            except (ParameterError, PluginError):
                raise
            except Exception as e:
                raise ParameterError(f"parameter set {params.name!r} does not suit plugin {plug.name!r}: {e}") from e
        self.manager = trial
        self.params = params
        self._snapshot = snap
        warm_up.warm_up()
        self._warm_up(params)
        return report

    def _warm_up(self, params: ParameterSet) -> None:
        """Prepare the plugins once for a 1 m walk, so what they build once per parameter set (a heuristic's step
        table: seconds when not cached on disk) is not paid out of the first request's time budget.

        It waits for a running plan: plugins kept from the old set are shared with it, and preparing reconfigures
        them."""
        sep = Robot.from_params(params).separation
        start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
        # a goal yaw on a lattice bin, and one half a bin off it: the heuristic's table differs where the yaw
        # tolerance reaches the neighbouring bins (with the default tolerance, yaws within ~2 mrad of a half bin)
        half_bin = math.pi / max(params.get_int("collision_check/num_angle_bins", 32), 1)
        for yaw in (0.0, half_bin):
            goal = Feet.from_pose(Pose.from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, yaw), sep)
            try:
                with self._plan_lock:
                    self.environment(start, goal, None, "2d", heuristics=True, shared=True)
            except Exception:  # only costs the first request time
                log.warning("planner: warming up parameter set %s failed", params.name, exc_info=True)
                return
        # one short plan, so the compiled search kernel is loaded (about 50 ms from numba's cache) before a request
        goal = Feet.from_pose(Pose.from_xyz_rpy(0.5, 0.0, 0.0), sep)
        res = self.plan(StepPlanRequest(goal=goal, start=start, mode="2d", max_planning_time=120.0,
                                        first_solution_only=True), None)
        if not res.ok:
            log.warning("planner: the warm-up plan of parameter set %s failed: %s", params.name, res.message)

    def describe(self) -> list[dict[str, Any]]:
        """The active plugins (introspection)."""
        return self.manager.describe()

    def plan(self, request: StepPlanRequest, terrain: Any | None, *, start: Feet | None = None,
             cancel: threading.Event | None = None, on_progress: Callable[[dict], None] | None = None,
             on_solution: Callable[[StepPlan, dict], None] | None = None) -> StepPlanResult:
        """Plan from ``start`` (or the request's start) to the request's goal; never raises for bad input.

        One plan runs at a time per Planner (concurrent calls wait); ``load`` may run meanwhile: a running plan
        keeps the plugin instances and parameters it started with."""
        with self._plan_lock:
            params, plugins = self.params, self._snapshot
            if params is None or plugins is None:
                return _failure(ErrorCode.INVALID_PARAMETERS, "no parameter set loaded (call load() first)")

            def one(req: StepPlanRequest, feet: Feet | None,
                    solution: Callable[[StepPlan, dict], None] | None) -> StepPlanResult:
                try:
                    return self._plan(req, terrain, feet, cancel, on_progress, solution, params, plugins)
                except PlanningFailure as e:
                    return _failure(e.code, e.message)
                except (ParameterError, PluginError) as e:
                    return _failure(ErrorCode.INVALID_PARAMETERS, str(e))
                except ValueError as e:
                    return _failure(ErrorCode.INVALID_PARAMETERS, f"bad request or parameters: {e}")

            first = start if start is not None else request.start
            if not request.waypoints or first is None:
                return one(request, start, on_solution)
            return route.plan_through(one, request, first, params.get_float("search/max_planning_time", 2.0),
                                      cancel, on_solution)

    def _plan(self, request: StepPlanRequest, terrain: Any, start: Feet | None, cancel: threading.Event | None,
              on_progress: Callable[[dict], None] | None, on_solution: Callable[[StepPlan, dict], None] | None,
              params: ParameterSet, plugins: PluginSnapshot) -> StepPlanResult:
        t_start = time.perf_counter()
        robot = Robot.from_params(params)
        start = start if start is not None else request.start
        if start is None:
            return _failure(ErrorCode.INVALID_START, "no start feet: the request has none and none were given")
        if request.mode not in ("3d", "2d"):
            return _failure(ErrorCode.INVALID_PARAMETERS, f"mode must be '3d' or '2d', got {request.mode!r}")
        if request.start_foot not in ("auto", "left", "right"):
            return _failure(ErrorCode.INVALID_PARAMETERS, "start_foot must be auto, left or right")
        goal_given_z = isinstance(request.goal, Feet)
        goal = request.goal if isinstance(request.goal, Feet) else feet_from_pose(request.goal, robot.separation)
        for what, feet in (("start", start), ("goal", goal)):
            vals = np.concatenate([feet.left.pose.position, feet.right.pose.position,
                                   feet.left.pose.orientation, feet.right.pose.orientation])
            if not np.all(np.isfinite(vals)):
                code = ErrorCode.INVALID_START if what == "start" else ErrorCode.INVALID_GOAL
                return _failure(code, f"the {what} feet have non-finite coordinates")
        mode = request.mode
        floor_z = 0.5 * (start.left.pose.z + start.right.pose.z)
        via = route.path_between(request.body_path, start.center(), goal.center()) if request.body_path else []
        lattice, why = self.search_region(params, start, goal, terrain, mode, via)
        if why:
            return _failure(ErrorCode.INVALID_GOAL, why)
        placeholder = tuple(FootPose(i, 0.0, 0.0) for i in (0, 1))
        ctx = PlanningContext(params=params, robot=robot, mode=mode, terrain=terrain, lattice=lattice, start=start,
                              goal=goal, goal_poses=placeholder, floor_z=floor_z)
        ctx.occupancy = occupancy_grids(request, ctx)
        if request.body_path:
            ctx.cache["body_path"] = np.array([[p.x, p.y] for p in request.body_path])
        for plug in plugins.all():
            plug.configure(params)
        limits = ContactLimits.from_params(params)
        why = check_start(ctx, plugins.terrain, start, limits)
        if why:
            return _failure(ErrorCode.INVALID_START, why)
        goal_feet, why = place_goal(ctx, plugins.terrain, goal, limits, goal_given_z)
        if why:
            return _failure(ErrorCode.INVALID_GOAL, why)
        ctx.goal_poses = (goal_feet[0], goal_feet[1])
        moving = leg_index(first_moving_foot(start, goal, request.start_foot))
        stance = foot_pose(start[LEG_NAMES[other(moving)]])
        swing = foot_pose(start[LEG_NAMES[moving]])
        tol = request.goal_tolerance or {}
        bins = lattice.bins
        tol_xy = max(float(tol.get("xy", params.get_float("goal_tolerance/xy", 0.05))), 0.75 * lattice.cell)
        tol_yaw = max(float(tol.get("yaw", params.get_float("goal_tolerance/yaw", 0.1))), 0.51 * 2 * math.pi / bins)
        self._fill_bounds(ctx, plugins, (tol_xy, tol_yaw))
        env = FootstepEnvironment(ctx, plugins, stance, swing, (tol_xy, tol_yaw), self.placements)
        env.max_steps = max(0, int(request.max_steps))
        budget = request.max_planning_time if request.max_planning_time > 0 else params.get_float(
            "search/max_planning_time", 2.0)
        t_prep = time.perf_counter()
        for plug in plugins.all():
            t0 = time.perf_counter()
            try:
                plug.prepare(ctx)
            except PlanningFailure as e:
                if e.code != ErrorCode.NO_SOLUTION:
                    raise
                raise PlanningFailure(e.code, failure_reasons.explain(ctx, params, e.message, True)) from e
            env.timer.add(plug.name, time.perf_counter() - t0)
            if time.perf_counter() - t_start >= budget:
                now = time.perf_counter()
                return _failure(ErrorCode.TIMEOUT, f"the budget of {budget:.2f} s ran out while preparing the plan "
                                f"({plug.name}: {now - t0:.2f} s)",
                                {"expansions": 0, "planning_time": now - t_start, "preparation_time": now - t_prep,
                                 "search_status": "not_started", "plugin_time": dict(env.timer.seconds)})
        prep_time = time.perf_counter() - t_prep
        why = self._check_goal_collision(env, goal_feet)
        if why:
            return _failure(ErrorCode.INVALID_GOAL, why)
        max_time = max(0.0, budget - (time.perf_counter() - t_start))
        limits_s = SearchLimits(max_time=max_time, deadline=t_start + budget,
                                max_expansions=int(request.max_expansions),
                                max_depth=int(request.max_steps), first_solution_only=request.first_solution_only,
                                initial_epsilon=params.get_float("search/initial_epsilon", 8.0),
                                decrease_epsilon=params.get_float("search/decrease_epsilon", 1.0),
                                progress_period=1.0 / max(params.get_float("search/feedback_rate", 10.0), 1e-3))
        solutions: list[StepPlan] = []

        def solution_cb(path: list[int], cost: float, eps: float) -> None:
            if on_solution is None:
                return
            plan = self._build_plan(env, path, request, params, plugins, eps, time.perf_counter() - t_start)
            on_solution(plan, {"cost": cost, "epsilon": eps, "elapsed": time.perf_counter() - t_start,
                               "steps": len(plan.steps)})
            solutions.append(plan)

        model = fused_model(env, limits_s.max_depth) if params.get_bool("search/compiled", True) else None
        if model is not None:
            search: ARAStar = FusedSearch(env, model, limits_s, cancel, solution_cb, on_progress, env.poses_xy_yaw)
        else:
            search = ARAStar(env, limits_s, cancel, solution_cb, on_progress, env.poses_xy_yaw)
        one = lambda v: np.array([v])
        h0 = float(env.heuristic(stance.leg, one(stance.x), one(stance.y), one(stance.z), one(stance.yaw), swing)[0])
        s0 = env.shaping(stance.leg, one(stance.x), one(stance.y), one(stance.z), one(stance.yaw), swing)
        res = search.run(env.start_key, -1, h0, float(s0[0]) if s0 is not None else 0.0)
        elapsed = time.perf_counter() - t_start
        stats = {"expansions": res.expansions, "deferred": res.deferred, "successors_evaluated": env.successors,
                 "time_to_first_solution": None if res.time_to_first_solution is None
                 else res.started_at - t_start + res.time_to_first_solution,
                 "final_epsilon": res.epsilon if res.path else None, "planning_time": elapsed,
                 "search_time": res.elapsed, "preparation_time": prep_time, "solutions": res.solutions,
                 "search_status": res.status, "placements_computed": env.cache.computed,
                 "placements_reused": env.cache.reused,
                 "proven_optimal": bool(res.path is not None and res.status == "optimal" and env.proves_optimality()),
                 "optimal_in_search": bool(res.path is not None and res.status == "optimal"
                                           and env.heuristic_admissible()),
                 "heuristic_admissible": env.heuristic_admissible(),
                 "plugin_time": dict(env.timer.seconds),
                 "search_kernel": "compiled" if model is not None else f"python: {why_not(env) or 'search/compiled is off'}",
                 "epsilon_times": [[e, res.started_at - t_start + t] for e, t, _ in res.epsilon_times]}
        if res.path is None:
            partial = None
            if res.best_partial and len(res.best_partial) > 1:
                partial = self._build_plan(env, res.best_partial, request, params, plugins, float("nan"), elapsed)
                partial.data["partial"] = True
            if res.status == "cancelled":
                return _failure(ErrorCode.CANCELLED, "planning was cancelled before a plan was found", stats, partial)
            if res.status == "timeout":
                return _failure(ErrorCode.TIMEOUT, failure_reasons.explain(
                    ctx, params, f"no plan found within {budget:.2f} s ({res.expansions} expansions, "
                    f"{res.started_at - t_start:.2f} s before the search)", False),
                    stats, partial)
            if res.status == "expansions":
                return _failure(ErrorCode.NO_SOLUTION, f"no plan within the budget of {request.max_expansions} "
                                "expansions", stats, partial)
            extra = f" within {request.max_steps} steps" if request.max_steps else ""
            return _failure(ErrorCode.NO_SOLUTION, failure_reasons.explain(
                ctx, params, f"no sequence of valid steps reaches the goal{extra} ({res.expansions} states expanded)",
                not extra, env if res.expansions <= 1 else None), stats, partial)
        plan = self._build_plan(env, res.path, request, params, plugins, res.epsilon, elapsed)
        stats["plugin_time"] = dict(env.timer.seconds)
        if res.status == "cancelled":
            return _failure(ErrorCode.CANCELLED, "planning was cancelled; the plan is the best found so far",
                            stats, plan)
        return StepPlanResult(plan=plan, stats=stats)

    def _fill_bounds(self, ctx: PlanningContext, plugins: PluginSnapshot, tolerance: tuple[float, float]) -> None:
        """What heuristics may rely on: the step costs' declared lower bound, the step set the reachability
        polygon enforces (None without one), the goal tolerance and where to cache tables."""
        ctx.cache["cost_bound"] = combined_cost_bound(plugins.costs)
        polys = [r for r in plugins.reachability if isinstance(r, ReachabilityPolygon)]
        if polys:
            r = polys[0]
            ctx.cache["step_set"] = StepSet(tuple(map(tuple, np.round(r.poly, 6).tolist())), float(r.tolerance),
                                            float(r.yaw_lo - r.yaw_tol), float(r.yaw_hi + r.yaw_tol))
        ctx.cache["goal_tolerance"] = tolerance
        ctx.cache["cache_dir"] = self.cache_dir

    def environment(self, start: Feet, goal: Feet, terrain: Any | None, mode: str = "3d",
                    occupancy: dict[str, OccupancyGrid] | None = None,
                    heuristics: bool = False, shared: bool = False,
                    around: list[tuple[float, float]] | None = None) -> FootstepEnvironment:
        """A configured expansion environment without a search (for checking and editing plans; with
        ``heuristics`` also the heuristics, prepared as for a plan). It runs on private copies of the plugins, so
        it may run beside a plan; ``shared`` prepares the shared instances (the warm-up, under the plan lock).
        ``around``: the (x, y) of the footholds a plan check reads; the lattice, and so what the plugins prepare,
        then covers only them and the start (``CHECK_MARGIN`` round them), not a search region to the goal."""
        params, plugins = self.params, self._snapshot
        if params is None or plugins is None:
            raise PluginError("no parameter set loaded (call load() first)")
        if not shared:
            plugins = plugins.private()
        for what, feet in (("start", start), ("goal", goal)):
            vals = np.concatenate([feet.left.pose.position, feet.right.pose.position,
                                   feet.left.pose.orientation, feet.right.pose.orientation])
            if not np.all(np.isfinite(vals)):
                raise ValueError(f"the {what} feet have non-finite coordinates")
        if around is not None:
            lattice = self._region(params, start, start, None, [Pose.from_xyz_rpy(x, y, 0.0) for x, y in around],
                                   CHECK_MARGIN)
        else:
            lattice = self._region(params, start, goal, None)
        max_states = params.get_int("search/max_states", 50_000_000)
        if lattice.size > max_states:
            raise ValueError(f"the plan spans too large a region: {lattice.size} states over its start and goal, "
                             f"more than search/max_states = {max_states}")
        gp = tuple(foot_pose(f) for f in (goal.left, goal.right))
        ctx = PlanningContext(params=params, robot=Robot.from_params(params), mode=mode, terrain=terrain,
                              lattice=lattice, start=start, goal=goal, goal_poses=gp,
                              floor_z=0.5 * (start.left.pose.z + start.right.pose.z))
        ctx.occupancy = dict(occupancy or {}) or occupancy_grids(StepPlanRequest(goal=goal), ctx)
        for plug in plugins.all():
            plug.configure(params)
        tol = (max(params.get_float("goal_tolerance/xy", 0.05), 0.75 * lattice.cell),
               max(params.get_float("goal_tolerance/yaw", 0.1), 0.51 * lattice.bin_size))
        self._fill_bounds(ctx, plugins, tol)
        for plug in plugins.all():
            if heuristics or not isinstance(plug, HeuristicPlugin):
                plug.prepare(ctx)
        return FootstepEnvironment(ctx, plugins, foot_pose(start.right), foot_pose(start.left),
                                   tol if heuristics else (0.05, 0.1))

    def search_region(self, params: ParameterSet, start: Feet, goal: Feet, terrain: Any, mode: str,
                      via: list[Pose] = ()) -> tuple[Lattice | None, str | None]:
        """The lattice a plan from ``start`` to ``goal`` (round the body path ``via``) searches, or why the goal is
        out of reach of one plan (off the map, or a region larger than ``search/max_states``). Plan requests and
        goal checks share it."""
        lattice = self._region(params, start, goal, terrain if mode == "3d" else None, via)
        if lattice is None:
            return None, "the goal lies outside the terrain map"
        max_states = params.get_int("search/max_states", 50_000_000)
        if lattice.size > max_states:
            return None, (f"the goal is too far for one plan: the search region has {lattice.size} states, more "
                          f"than search/max_states = {max_states}")
        return lattice, None

    def _region(self, params: ParameterSet, start: Feet, goal: Feet, terrain: Any,
                via: list[Pose] = (), margin: float | None = None) -> Lattice | None:
        """The lattice over start, goal and the points ``via`` plus a margin (``search/region_margin`` unless given;
        inside the map in 3D)."""
        margin = params.get_float("search/region_margin", 1.5) if margin is None else margin
        xs = [start.left.pose.x, start.right.pose.x, goal.left.pose.x, goal.right.pose.x, *(p.x for p in via)]
        ys = [start.left.pose.y, start.right.pose.y, goal.left.pose.y, goal.right.pose.y, *(p.y for p in via)]
        x0, x1, y0, y1 = min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin
        if terrain is not None:
            mx, my = terrain.x_range, terrain.y_range
            x0, x1, y0, y1 = max(x0, mx[0]), min(x1, mx[1]), max(y0, my[0]), min(y1, my[1])
            if x1 <= x0 or y1 <= y0:
                return None
            sx, sy = xs[:2], ys[:2]
            x0, x1 = min(x0, min(sx) - 0.3), max(x1, max(sx) + 0.3)
            y0, y1 = min(y0, min(sy) - 0.3), max(y1, max(sy) + 0.3)
        return Lattice.covering(params.get_float("collision_check/cell_size", 0.02),
                                params.get_int("collision_check/num_angle_bins", 32), (x0, x1), (y0, y1))

    def _check_goal_collision(self, env: FootstepEnvironment, goal: list[FootPose]) -> str | None:
        """Each goal foot, with the other as stance, must pass the collision checks."""
        for leg in (0, 1):
            g, s = goal[leg], goal[other(leg)]
            one = lambda v: np.array([v], float)
            b = StepBatch.build(leg, s, g, one(g.x), one(g.y), one(g.yaw), one(g.z), one(g.roll), one(g.pitch))
            for plug in env.p.collisions:
                if not plug.free(env.ctx, b).all():
                    return f"the {LEG_NAMES[leg]} goal foot collides ({plug.name})"
        return None

    def _build_plan(self, env: FootstepEnvironment, path: list[int], request: StepPlanRequest,
                    params: ParameterSet, plugins: PluginSnapshot, eps: float, elapsed: float) -> StepPlan:
        """Steps along a state path, re-evaluated one by one for their cost, risk and swing data."""
        poses = [env.start_swing, env.pose(path[0])]
        for k in path[1:]:
            poses.append(env.ctx.goal_foot(other(poses[-1].leg)) if k >= env.size else env.pose(k))
        steps: list[Step] = []
        befores, stances = [], []
        for i in range(2, len(poses)):
            before, stance, after = poses[i - 2], poses[i - 1], poses[i]
            one = lambda v: np.array([v], float)
            b = StepBatch.build(after.leg, stance, before, one(after.x), one(after.y), one(after.yaw), one(after.z),
                                one(after.roll), one(after.pitch), support=one(after.support))
            ev = env.evaluate(b)
            ok = len(ev) == 1
            src = ev if ok else b
            step = Step(index=len(steps), foot=to_foot(after), swing_height=float(src.swing_height[0]) or
                        env.ctx.robot.swing_height, step_duration=float(src.step_duration[0]) or
                        env.ctx.robot.step_duration, cost=float(src.cost[0]),
                        risk=float(np.clip(src.risk[0], 0.0, 1.0)), valid=ok, support=float(after.support))
            step.data["_before"] = [before.x, before.y, before.z]
            steps.append(step)
            befores.append(before)
            stances.append(stance)
        plan = StepPlan(id=request.id, start=env.ctx.start.copy(),
                        goal=Feet(to_foot(env.ctx.goal_poses[0]), to_foot(env.ctx.goal_poses[1])), steps=steps,
                        cost=float(sum(s.cost for s in steps)), parameter_set=params.name,
                        parameter_revision=params.revision,
                        terrain_version=int(getattr(env.ctx.terrain, "version", -1)) if env.ctx.terrain is not None
                        else -1, final_epsilon=eps, planning_time=elapsed)
        for plug in plugins.post:
            plan = plug.process_plan(env.ctx, plan)
        if plugins.swing is not None:
            t0 = time.perf_counter()
            plan = plugins.swing.plan_swings(env.ctx, plan, befores)
            env.timer.add(plugins.swing.name, time.perf_counter() - t0)
        fill_support_polygons(env.ctx, plugins.terrain, plan.steps)
        time_plan(plan, TimingLimits.from_params(params))
        for s, before, stance in zip(plan.steps, befores, stances):
            s.data.pop("_before", None)
            if plugins.msg is not None:
                plugins.msg.fill_step(env.ctx, s, before, stance)
        if plugins.msg is not None:
            plugins.msg.fill_plan(env.ctx, plan)
        plan.data.setdefault("mode", env.ctx.mode)
        return plan
