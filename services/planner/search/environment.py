"""The footstep environment: the graph ARA* searches, one batch of candidate steps per expansion.

It holds a request's prepared plugins, placements and lattice. One expansion = one batch: the state
generators propose every swing placement at once, placements come from the request's placement cache (one
TerrainModel call for the new cells), then reachability, collision, post-processing, costs and heuristics
each run once over the surviving arrays. ``Planner`` (planner.py) builds it; both searches run over it.
"""

from __future__ import annotations

import copy
import functools
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.model.geometry import wrap_angle
from common.model.messages import StepPlanRequest
from common.pluginlib.plugins import PluginManager
from services.planner.core.plugin_types import (
    BodyPathPlanner,
    CollisionCheckPlugin,
    HeuristicPlugin,
    OccupancyGrid,
    PlanningContext,
    PostProcessPlugin,
    ReachabilityPlugin,
    StateGeneratorPlugin,
    StepCostEstimatorPlugin,
    StepPlanMsgPlugin,
    SwingPlanner,
    TerrainModelPlugin,
)
from services.planner.core.state import FootPose, StepBatch, other
from services.planner.placement.store import (
    ContactLimits,
    PlacementCache,
    PlacementStore,
)

log = logging.getLogger("footstep.planner")


@dataclass
class PluginSnapshot:
    """The plugin instances one plan runs with, by type, in set order."""

    generators: list[StateGeneratorPlugin]
    reachability: list[ReachabilityPlugin]
    costs: list[StepCostEstimatorPlugin]
    heuristics: list[HeuristicPlugin]
    collisions: list[CollisionCheckPlugin]
    post: list[PostProcessPlugin]
    msg: StepPlanMsgPlugin | None
    terrain: TerrainModelPlugin | None
    body: BodyPathPlanner | None = None
    swing: SwingPlanner | None = None

    @classmethod
    def of(cls, m: PluginManager) -> PluginSnapshot:
        return cls(m.get_plugins(StateGeneratorPlugin), m.get_plugins(ReachabilityPlugin),
                   m.get_plugins(StepCostEstimatorPlugin), m.get_plugins(HeuristicPlugin),
                   m.get_plugins(CollisionCheckPlugin), m.get_plugins(PostProcessPlugin),
                   m.get_plugin(StepPlanMsgPlugin), m.get_plugin(TerrainModelPlugin), m.get_plugin(BodyPathPlanner),
                   m.get_plugin(SwingPlanner))

    def all(self) -> list[Any]:
        out = (self.generators + self.reachability + self.collisions + self.post + self.costs + self.heuristics
               + [p for p in (self.msg, self.terrain, self.body, self.swing) if p is not None])
        seen, uniq = set(), []
        for p in out:
            if id(p) not in seen:
                seen.add(id(p))
                uniq.append(p)
        return uniq

    def private(self) -> PluginSnapshot:
        """The same plugins as shallow copies: configuring and preparing them leaves the shared instances (which
        a running plan may be using) untouched."""
        copies: dict[int, Any] = {}

        def own(p: Any) -> Any:
            return copies.setdefault(id(p), copy.copy(p)) if p is not None else None

        return PluginSnapshot(*([own(p) for p in group] for group in (self.generators, self.reachability, self.costs,
                                                                     self.heuristics, self.collisions, self.post)),
                              own(self.msg), own(self.terrain), own(self.body), own(self.swing))

    def missing(self) -> list[str]:
        need = {"StateGeneratorPlugin": self.generators, "TerrainModelPlugin": self.terrain}
        return [k for k, v in need.items() if not v]


class Timer:
    """Accumulated seconds per plugin instance name."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, name: str, dt: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + dt


class FootstepEnvironment:
    """The search graph: lattice states, batched expansion, the two-foot goal."""

    def __init__(self, ctx: PlanningContext, plugins: PluginSnapshot, start_stance: FootPose,
                 start_swing: FootPose, goal_tolerance: tuple[float, float], store: PlacementStore | None = None):
        self.ctx = ctx
        self.p = plugins
        self.lat = ctx.lattice
        self.size = self.lat.size
        self.goal_key = self.size
        self.timer = Timer()
        self._store = store
        self.limits = ContactLimits.from_params(ctx.params).planning()
        self.max_risk = ctx.params.get_float("search/max_risk", 1.0)
        self.tol_xy, self.tol_yaw = goal_tolerance
        ix, iy, ib, _ = self.lat.snap(start_stance.x, start_stance.y, start_stance.yaw)
        self.start_key = int(self.lat.key(ix, iy, ib, start_stance.leg))
        self.start_stance = start_stance
        self.start_swing = start_swing
        self.successors = 0
        self.max_steps = 0
        self.pre_reach = [r for r in plugins.reachability if getattr(r, "terrain_free", False)]
        self.post_reach = [r for r in plugins.reachability if not getattr(r, "terrain_free", False)]
        poly_r = np.hypot(ctx.params.get_floats("step_range/x"), ctx.params.get_floats("step_range/y")).max()
        self.reach = 2.0 * float(poly_r) + ctx.lattice.cell
        self.shapers = [h for h in plugins.heuristics if callable(getattr(h, "shaping", None))
                        and getattr(h, "use_guide", True)]
        self.shapes = bool(self.shapers)

    @functools.cached_property
    def cache(self) -> PlacementCache:
        """The request's placements, fitted to the store on first use: a plan check, which places its footholds
        through the terrain model itself, never pays for fitting a store to the map."""
        return PlacementCache(self.ctx, self.p.terrain, self._store)

    def defer_factor(self) -> int:
        """Lattice cells across the coarse cell in which the search expands one state while epsilon > 1 (1: all).

        ``search/defer_cell`` metres, by default the step set's sampling (the state generators', once prepared):
        the successors of a state within one sampling of an expanded one interleave with that one's at the
        sampling's spacing, so they add few new places to stand; such states wait in INCONS for the next
        iteration, which epsilon 1 searches in full."""
        spacing = [float(g.spacing) for g in self.p.generators if getattr(g, "spacing", None)]
        default = min(spacing) if spacing else self.ctx.params.get_float("step_range/sampling", 0.04)
        cell = self.ctx.params.get_float("search/defer_cell", default)
        return max(1, int(round(cell / self.lat.cell)))

    def coarse_key(self, key: int, factor: int) -> int:
        """The coarse cell of a state (``Lattice.coarse_key``), or -1 for a state at the goal, which is never
        deferred (the closing step is tried from it)."""
        return -1 if self.at_goal(self.pose(key)) else self.lat.coarse_key(key, factor)

    def pose(self, key: int) -> FootPose:
        """The foot of a state (-1: the start's swing foot before its first step)."""
        if key == self.start_key:
            return self.start_stance
        if key < 0:
            return self.start_swing
        leg, x, y, yaw, ck = self.lat.decode(key)
        v = self.cache.row(ck)
        return FootPose(leg, x, y, float(v[0]), float(v[1]), float(v[2]), yaw, float(v[3]))

    def poses_xy_yaw(self, keys: np.ndarray) -> np.ndarray:
        """(K, 3) x, y, yaw of states (for progress displays)."""
        out = np.zeros((len(keys), 3))
        for i, k in enumerate(keys.tolist()):
            f = self.pose(int(k)) if k < self.size else self.ctx.goal_poses[0]
            out[i] = (f.x, f.y, f.yaw)
        return out

    def at_goal(self, f: FootPose) -> bool:
        g = self.ctx.goal_foot(f.leg)
        return (math.hypot(f.x - g.x, f.y - g.y) <= self.tol_xy
                and abs(float(wrap_angle(f.yaw - g.yaw))) <= self.tol_yaw)

    def evaluate(self, batch: StepBatch, prefiltered: bool = False, recheck: bool = False) -> StepBatch:
        """Reachability, collision, post-processing and costs over a batch; returns the valid candidates.

        ``prefiltered``: the terrain-free reachability rules already ran (in ``candidates``); ``recheck``: the
        steps are planned already, so the collision checks drop their planning margins (``recheck_free``)."""
        ctx, clock, t = self.ctx, time.perf_counter, self.timer
        reach = self.post_reach if prefiltered else self.p.reachability
        for group in (reach, self.p.collisions):
            for plug in group:
                if not len(batch):
                    return batch
                t0 = clock()
                ok = plug.reachable(ctx, batch) if group is reach else \
                    (plug.recheck_free(ctx, batch) if recheck else plug.free(ctx, batch))
                t.add(plug.name, clock() - t0)
                if not ok.all():
                    batch = batch.subset(ok)
        for plug in self.p.post:
            if not len(batch):
                return batch
            t0 = clock()
            ok = plug.process_batch(ctx, batch)
            t.add(plug.name, clock() - t0)
            if ok is not None and not ok.all():
                batch = batch.subset(ok)
        if not len(batch):
            return batch
        n = len(batch)
        cost, cmul, risk, rmul = np.zeros(n), np.ones(n), np.zeros(n), np.ones(n)
        valid = np.ones(n, bool)
        for plug in self.p.costs:
            t0 = clock()
            sc = plug.estimate(ctx, batch)
            t.add(plug.name, clock() - t0)
            cost = cost + sc.cost
            cmul = cmul * sc.cost_mult
            risk = risk + sc.risk
            rmul = rmul * sc.risk_mult
            valid = valid & sc.valid
        batch.cost = cost * cmul
        batch.risk = risk * rmul
        valid = valid & (batch.risk < self.max_risk) & np.isfinite(batch.cost)
        return batch if valid.all() else batch.subset(valid)

    def min_steps_left(self, batch: StepBatch, stance: FootPose) -> np.ndarray:
        """A lower bound on the steps still needed after each candidate (each step moves a foot <= ``reach``)."""
        g = self.ctx.goal_foot(batch.leg)
        gs = self.ctx.goal_foot(stance.leg)
        e = np.maximum(np.hypot(batch.x - g.x, batch.y - g.y) - self.tol_xy, 0.0)
        es = max(math.hypot(stance.x - gs.x, stance.y - gs.y), 0.0)
        own = 2 * np.ceil(e / self.reach)
        other_foot = max(2 * math.ceil(es / self.reach) - 1, 1)
        return np.maximum(own, other_foot)

    def heuristic(self, leg: int, x: np.ndarray, y: np.ndarray, z: np.ndarray, yaw: np.ndarray,
                  stance: FootPose | None) -> np.ndarray:
        h = np.zeros(len(x))
        clock = time.perf_counter
        for plug in self.p.heuristics:
            t0 = clock()
            h = h + plug.estimate(self.ctx, leg, x, y, z, yaw, stance)
            self.timer.add(plug.name, clock() - t0)
        return h

    def shaping(self, leg: int, x: np.ndarray, y: np.ndarray, z: np.ndarray, yaw: np.ndarray,
                stance: FootPose | None) -> np.ndarray | None:
        """The heuristics' shaping terms (used while epsilon > 1 only), or None when no plugin has one."""
        if not self.shapers:
            return None
        out = np.zeros(len(x))
        clock = time.perf_counter
        for plug in self.shapers:
            t0 = clock()
            s = plug.shaping(self.ctx, leg, x, y, z, yaw, stance)
            self.timer.add(plug.name, clock() - t0)
            if s is not None:
                out = out + s
        return out

    def proves_optimality(self) -> bool:
        """True when epsilon 1 proves the plan optimal: the heuristic is admissible (``heuristic_admissible``)
        and no search-stage plugin reads where the swing foot starts. A state is one foot pose that keeps only
        its cheapest way in; when a step's cost or validity depends on the foot before, a dearer way in may lead
        on more cheaply, and the bound holds only over the states as merged (``optimal_in_search``)."""
        p = self.p
        stages = [*p.generators, *p.reachability, *p.collisions, *p.post, *p.costs]
        return self.heuristic_admissible() and not any(plug.reads_swing_start(self.ctx) for plug in stages)

    def heuristic_admissible(self) -> bool:
        """True when the summed heuristic is admissible under the active cost model: one heuristic plugin that
        says so (a sum of two admissible ones need not be), or none at all with costs known to be >= 0."""
        hs = self.p.heuristics
        if not hs:
            return bool(self.ctx.cache.get("cost_bound") and self.ctx.cache["cost_bound"].exact)
        if len(hs) != 1:
            return False
        fn = getattr(hs[0], "admissible", None)
        return bool(fn(self.ctx)) if callable(fn) else False

    def closing_batch(self, stance: FootPose, before: FootPose) -> StepBatch:
        """The final step: the other foot onto its goal pose, beside the stance foot."""
        g = self.ctx.goal_foot(other(stance.leg))
        one = lambda v: np.array([v], float)
        return StepBatch.build(g.leg, stance, before, one(g.x), one(g.y), one(g.yaw), one(g.z), one(g.roll),
                               one(g.pitch), support=one(g.support), key=np.array([self.goal_key]))

    def candidates(self, stance: FootPose, before: FootPose, leg: int) -> StepBatch:
        """Every generated placement snapped to the lattice, deduplicated, placed and terrain-checked."""
        clock = time.perf_counter
        xs, ys, yaws = [], [], []
        for gen in self.p.generators:
            t0 = clock()
            x, y, yaw = gen.generate(self.ctx, stance, before, leg)
            self.timer.add(gen.name, clock() - t0)
            xs.append(x), ys.append(y), yaws.append(yaw)
        x, y, yaw = (np.concatenate(a) for a in (xs, ys, yaws)) if len(xs) > 1 else (xs[0], ys[0], yaws[0])
        ck, x, y, yaw = self.lat.snap_unique(x, y, yaw)
        self.successors += len(ck)
        if self.pre_reach:
            z0 = np.full(len(ck), stance.z)
            flat = StepBatch.build(leg, stance, before, x, y, yaw, z0, z0 * 0.0, z0 * 0.0)
            ok = np.ones(len(ck), bool)
            for plug in self.pre_reach:
                t0 = clock()
                ok &= plug.reachable(self.ctx, flat)
                self.timer.add(plug.name, clock() - t0)
            ck, x, y, yaw = ck[ok], x[ok], y[ok], yaw[ok]
        t0 = clock()
        pl = self.cache.get(ck, x, y, yaw)
        self.timer.add(self.p.terrain.name, clock() - t0)
        ok = self.limits.ok(pl)
        keys = ck + leg * self.lat.cells_per_leg
        return StepBatch.build(leg, stance, before, x[ok], y[ok], yaw[ok], pl.z[ok], pl.roll[ok], pl.pitch[ok],
                               support=pl.support[ok], unknown=pl.unknown[ok], intrusion=pl.intrusion[ok],
                               key=keys[ok])

    def expand(self, state: int, parent: int, depth: int):
        if state >= self.size:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), None
        stance, before = self.pose(state), self.pose(parent)
        leg = other(stance.leg)
        batch = self.evaluate(self.candidates(stance, before, leg), prefiltered=True)
        if self.max_steps and len(batch):
            batch = batch.subset(depth + 1 + self.min_steps_left(batch, stance) <= self.max_steps)
        h = self.heuristic(leg, batch.x, batch.y, batch.z, batch.yaw, stance)
        sh = self.shaping(leg, batch.x, batch.y, batch.z, batch.yaw, stance)
        keys, cost = batch.key, batch.cost
        if self.at_goal(stance):
            close = self.evaluate(self.closing_batch(stance, before))
            if len(close):
                keys = np.concatenate([keys, close.key])
                cost = np.concatenate([cost, close.cost])
                h = np.concatenate([h, [0.0]])
                sh = np.concatenate([sh, [0.0]]) if sh is not None else None
        return keys, cost, h, sh


def occupancy_grids(request: StepPlanRequest, ctx: PlanningContext) -> dict[str, OccupancyGrid]:
    """Occupancy grids from the request (``data.occupancy_grid[_body]``) or, in 2D mode, from the terrain."""
    out: dict[str, OccupancyGrid] = {}
    for key, level in (("occupancy_grid", "foot"), ("occupancy_grid_body", "body")):
        if key in request.data:
            out[level] = OccupancyGrid.from_dict(request.data[key])
    t = ctx.terrain
    if ctx.mode == "2d" and t is not None:
        with np.errstate(invalid="ignore"):
            rel = t.height - ctx.floor_z
        foot_h = ctx.params.get_float("obstacle_height", 0.05)
        body_h = ctx.params.get_float("upper_body/min_height", 0.6)
        out.setdefault("foot", OccupancyGrid(t.resolution, t.origin, np.nan_to_num(rel, nan=0.0) > foot_h))
        out.setdefault("body", OccupancyGrid(t.resolution, t.origin, np.nan_to_num(rel, nan=0.0) > body_h))
    return out
