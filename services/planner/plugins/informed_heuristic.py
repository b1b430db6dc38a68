"""The informed heuristic: an admissible, robot-aware cost-to-go from step tables, plus a shaping pull.

Its per-candidate arithmetic is compiled in ``informed_heuristic_kernel.admissible`` (beside this file), which
both searches call; its step count from tables is in ``informed_heuristic_tables`` (beside it too), and the
tables come from ``heuristic.table_cache``."""
from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.sparse.csgraph import dijkstra

from common.model.errors import ErrorCode
from common.model.geometry import wrap_angle
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import HeuristicPlugin, PlanningContext, PlanningFailure
from services.planner.core.state import FootPose, other
from services.planner.heuristic import block_kernel, grid_distance_kernel
from services.planner.heuristic.cell_grid import CellGrid, neighbour_offsets
from services.planner.heuristic.cost_bound import CostBound
from services.planner.heuristic.guide import TerrainGuide, clear_of, require_connected
from services.planner.heuristic.step_table import StepSet
from services.planner.plugins import informed_heuristic_kernel
from services.planner.plugins.informed_heuristic_tables import StepTableBound


class InformedHeuristic(StepTableBound, HeuristicPlugin):
    """An admissible cost-to-go built from the robot's step set and the active step costs, plus a shaping pull.

    The step costs declare what every step costs at least (``cost_bound``): ``per_step + per_metre * travel +
    per_radian * turn`` of the swing foot. Over the rest of the walk each foot still has to travel to its goal
    foot and turn to its heading, and the walk still needs some number of steps, so

        h = per_step * N + per_metre * (D_foot + D_stance) + per_radian * (T_foot + T_stance)

    where D is the larger of the straight distance and a terrain-aware grid distance (terrain only adds: a
    foot can only stand on known cells, and its consecutive footholds differ in height by at most twice the
    max step height), T is the remaining turn, both less the goal tolerance for one foot and in full for the
    other (the closing step puts one foot exactly on its goal foot; the smaller of the two choices is taken),
    and N is the larger of what distance and turn alone force (a foot moves at most ``StepSet.pair_reach``
    and turns at most the whole lattice bins of two steps per move) and free-space step tables
    (``step_table``: the fewest steps the robot's own step set needs until each leg's foot stands on its goal
    foot, by breadth-first search, looked up from the placed foot and from the stance one step earlier; both
    feet must arrive, and the one standing at the closing step a step before the end: ``finish_steps``). Two
    tables, the larger count taken: a coarse one (``table/resolution``, any goal yaw) and, for goal yaws near a
    quarter turn from +x, a lattice table over the planner's own cells and moves (``table/lattice``,
    ``table/lattice_radius``), whose counts carry no per-step cell slack. A request with a goal tolerance of its
    own derives its tables from the loaded ones (``covering_table``), never computing one. None of the three
    terms can exceed what the plan will be charged, so their sum cannot either: with ``scale`` <= 1 the
    heuristic is admissible.

    Shaping, used only while epsilon > 1 (``shaping``): with ``guide`` on (the default), the former informed
    estimate (``TerrainGuide``: a generous step count and, with ``heading_cost`` > 0, a pull to face the path
    ``heading_distance`` ahead) raises the heuristic where it is higher, so first plans come in a few
    expansions; the epsilon = 1 iteration orders by the admissible part alone. A request's body path
    (``StepPlanRequest.body_path``) steers only this shaping (the guide's distances lead along it), never the
    admissible part. A start not connected to the goal fails fast with NO_SOLUTION.

    Compiled search: calls ``plugins/informed_heuristic_kernel.admissible`` too (one copy of the arithmetic).
    """

    lookup_name = "informed_heuristic"

    def configure(self, params: ParameterSet) -> None:
        self.res = float(self.setting(params, "bound_resolution", 0.15))
        self.max_dz = params.get_float("max_step_height", 0.20)
        self.settle = params.get_float("foot_contact_support/max_settle", 0.02)
        self.scale = float(self.setting(params, "scale", 1.0))
        self.use_guide = bool(self.setting(params, "guide", True))
        self.guide = TerrainGuide(self.setting)
        self.guide.configure(params)
        self.heading_cost = self.guide.heading_cost if self.use_guide else 0.0
        self.unreachable_cost = float(self.setting(params, "unreachable_cost", 1000.0))
        self.table_res = float(self.setting(params, "table/resolution", 0.03))
        self.table_radius = float(self.setting(params, "table/radius", 3.3))
        self.use_table = bool(self.setting(params, "table/enabled", True))
        self.use_lattice = bool(self.setting(params, "table/lattice", True))
        self.lattice_radius = float(self.setting(params, "table/lattice_radius", 3.3))
        self.lattice_cells = float(self.setting(params, "table/lattice_cells", 3.6e6))
        self._params = params

    # -- what the bound rests on --------------------------------------------------------------------------------

    def _step_set(self, ctx: PlanningContext) -> tuple[StepSet, bool]:
        """The step set the active reachability enforces (given by the planner), or one from the parameters."""
        given = ctx.cache.get("step_set")
        if given is not None:
            return given, True
        p = ctx.params
        lo, hi = p.get_floats("step_range/yaw", [-0.30, 0.40])
        poly = tuple(zip(p.get_floats("step_range/x"), p.get_floats("step_range/y")))
        return StepSet(poly, 0.75 * ctx.lattice.cell, lo, hi), False

    def _cost_bound(self, ctx: PlanningContext) -> CostBound:
        given = ctx.cache.get("cost_bound")
        if given is not None:
            return given
        p = ctx.params
        return CostBound(p.get_float("const_step_cost_estimator/step_cost", 0.1),
                         p.get_float("euclidean_step_cost_estimator/weight", 0.5),
                         p.get_float("euclidean_step_cost_estimator/rotation_weight", 0.0), exact=False)

    def admissible(self, ctx: PlanningContext) -> bool:
        return self._admissible

    def prepare(self, ctx: PlanningContext) -> None:
        steps, steps_known = self._step_set(ctx)
        self.bound = self._cost_bound(ctx)
        self.tol_xy, self.tol_yaw = ctx.cache.get("goal_tolerance", (self._params.get_float("goal_tolerance/xy", 0.05),
                                                                     self._params.get_float("goal_tolerance/yaw", 0.1)))
        self.reach = steps.max_reach
        self.swing_reach = steps.pair_reach
        self.swing_turn = steps.pair_turn
        # a foot of the lattice turns by whole bins: over two steps at most the bins the yaw range holds
        b = ctx.lattice.bin_size
        self.own_turn = min(steps.pair_turn, (math.floor(steps.yaw_hi / b + 1e-9) - math.ceil(steps.yaw_lo / b - 1e-9)) * b)
        # a yaw range narrower than a lattice bin cannot turn a foot at all: any turn left needs endless steps
        self.own_turn, self.swing_turn = max(self.own_turn, 1e-9), max(self.swing_turn, 1e-9)
        self._admissible = steps_known and self.bound.exact and self.scale <= 1.0
        self.table = None
        self.lattice_tables: tuple = (None, None)
        self.goal_feet = ctx.goal_poses
        if self.use_table and self.bound.per_step > 0:
            self._prepare_tables(ctx, steps)
        self._prepare_grid(ctx)
        if self.use_guide:
            self.guide.prepare(ctx)
        self._last: tuple | None = None
        self._kernel_args = None
        self._pack()
        require_connected(ctx, self._lookup_around)

    # -- terrain-aware distance ----------------------------------------------------------------------------------

    def _prepare_grid(self, ctx: PlanningContext) -> None:
        """Per goal foot, a lower bound on the horizontal distance a foot must still travel (None: straight)."""
        key = self._grid_key(ctx)
        cached = ctx.cache.get("heuristic_grid")
        if cached is not None and cached[0] == key:
            _, self.grid, self.dist = cached
            return
        lat = ctx.lattice
        res = self.res
        x0, y0 = lat.ix0 * lat.cell - 0.5 * lat.cell, lat.iy0 * lat.cell - 0.5 * lat.cell
        w = max(2, int(math.ceil(lat.width * lat.cell / res)) + 1)
        h = max(2, int(math.ceil(lat.height * lat.cell / res)) + 1)
        t = ctx.terrain
        if t is not None and ctx.mode != "2d":
            # align the coarse grid to whole map cells, so a foot's map cell lies inside its coarse cell
            k = max(1, int(round(res / t.resolution)))
            res = k * t.resolution
            c0 = int(math.floor((x0 - t.origin[0]) / res))
            r0 = int(math.floor((y0 - t.origin[1]) / res))
            x0, y0 = t.origin[0] + c0 * res, t.origin[1] + r0 * res
            w = int(math.ceil((lat.ix0 * lat.cell + lat.width * lat.cell - x0) / res)) + 1
            h = int(math.ceil((lat.iy0 * lat.cell + lat.height * lat.cell - y0) / res)) + 1
            self.grid = CellGrid((x0, y0), (h, w), res)
            lo, hi, ok = self._height_bands(t, r0, c0, h, w, k)
        else:
            self.grid = CellGrid((x0, y0), (h, w), res)
            lo = hi = np.zeros((h, w))
            ok = self._clear_cells(ctx, self.grid)
        blocked = (~ok).any() or float(np.nanmax(np.where(ok, hi, -np.inf)) - np.nanmin(np.where(ok, lo, np.inf))) \
            > 2 * self.max_dz
        self.dist = self._dijkstra(ctx, self.grid, lo, hi, ok) if blocked else None
        ctx.cache["heuristic_grid"] = (key, self.grid, self.dist)

    def _grid_key(self, ctx: PlanningContext) -> tuple:
        t = ctx.terrain
        lat = ctx.lattice
        return (id(t), getattr(t, "map_id", None), getattr(t, "version", None), ctx.mode,
                tuple((round(g.x, 4), round(g.y, 4)) for g in ctx.goal_poses),
                (lat.ix0, lat.iy0, lat.width, lat.height), self.res, self.max_dz, self.settle,
                round(self.swing_reach, 4), round(self.tol_xy, 4))

    def _height_bands(self, t, r0: int, c0: int, h: int, w: int, k: int):
        """Per coarse cell of k x k map cells: lowest and highest known height, and whether any is known
        (compiled: ``block_kernel.height_bands``, equal to ``_height_bands_reference``)."""
        return block_kernel.height_bands(t.height, int(r0), int(c0), int(h), int(w), int(k), float(self.settle))

    def _height_bands_reference(self, t, r0: int, c0: int, h: int, w: int, k: int):
        """``_height_bands`` in numpy."""
        H, W = t.height.shape
        block = np.full((h * k, w * k), np.nan)
        r_lo, c_lo = r0 * k, c0 * k
        src_r0, src_c0 = max(0, r_lo), max(0, c_lo)
        src_r1, src_c1 = min(H, r_lo + h * k), min(W, c_lo + w * k)
        if src_r1 > src_r0 and src_c1 > src_c0:
            block[src_r0 - r_lo:src_r1 - r_lo, src_c0 - c_lo:src_c1 - c_lo] = t.height[src_r0:src_r1, src_c0:src_c1]
        cells = block.reshape(h, k, w, k)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lo = np.nanmin(cells, axis=(1, 3))
            hi = np.nanmax(cells, axis=(1, 3))
        ok = np.isfinite(lo)
        return np.where(ok, lo, 0.0), np.where(ok, hi + self.settle, 0.0), ok

    def _clear_cells(self, ctx: PlanningContext, cells: CellGrid) -> np.ndarray:
        """2D: cells where a foot centre may stand (clear of foot-level obstacles by the sole's half width)."""
        grid = ctx.occupancy.get("foot")
        if grid is None:
            return np.ones(cells.shape, bool)
        gx, gy = cells.centres()
        radius = 0.5 * ctx.robot.foot_size[1] - cells.res * math.sqrt(0.5) - grid.resolution
        return clear_of(grid, gx.ravel(), gy.ravel(), radius).reshape(cells.shape)

    def _dijkstra(self, ctx: PlanningContext, grid: CellGrid, lo: np.ndarray, hi: np.ndarray, ok: np.ndarray):
        """Shortest foot travel over cells linked when one step of the swing foot can join them: centres at most
        swing reach + a cell diagonal apart, heights compatible; each link counts its length less a diagonal
        (compiled: ``grid_distance_kernel.band_distances``, equal to ``_dijkstra_reference``)."""
        res = grid.res
        diag = res * math.sqrt(2.0)
        offsets = neighbour_offsets((self.swing_reach + diag) / res)
        lengths = np.array([max(math.hypot(di, dj) * res - diag, 1e-9) for di, dj in offsets], np.float64)
        offs = np.array(offsets, np.int64).reshape(-1, 2)
        ok_c, lo_c, hi_c = (np.ascontiguousarray(a) for a in (ok, np.asarray(lo, np.float64),
                                                              np.asarray(hi, np.float64)))
        return [grid_distance_kernel.band_distances(ok_c, lo_c, hi_c, offs, lengths, 2 * self.max_dz,
                                                    self._sources(ctx, grid, ok, leg)).reshape(grid.shape)
                for leg in (0, 1)]

    def _sources(self, ctx: PlanningContext, grid: CellGrid, ok: np.ndarray, leg: int) -> np.ndarray:
        """The flat cells a foot of ``leg`` may finish in (within the goal tolerance of its goal foot)."""
        gx, gy = grid.centres()
        g = ctx.goal_foot(leg)
        near = ok & (np.hypot(gx - g.x, gy - g.y) <= self.tol_xy + grid.res * math.sqrt(2.0))
        src = np.flatnonzero(near)
        if not len(src):
            raise PlanningFailure(ErrorCode.INVALID_GOAL, "the goal is not on traversable terrain")
        return src.astype(np.int64)

    def _dijkstra_reference(self, ctx: PlanningContext, grid: CellGrid, lo: np.ndarray, hi: np.ndarray,
                            ok: np.ndarray):
        """``_dijkstra`` with a scipy graph and search (the compiled one is checked against it)."""
        res = grid.res
        diag = res * math.sqrt(2.0)

        def link(a: tuple[slice, slice], b: tuple[slice, slice], di: int, dj: int) -> tuple[np.ndarray, np.ndarray]:
            joined = ok[a] & ok[b] & (np.maximum(lo[b] - hi[a], lo[a] - hi[b]) <= 2 * self.max_dz)
            return joined, np.full(int(joined.sum()), max(math.hypot(di, dj) * res - diag, 1e-9))
        graph = grid.graph(neighbour_offsets((self.swing_reach + diag) / res), link)
        return [dijkstra(graph, directed=False, indices=self._sources(ctx, grid, ok, leg), min_only=True)
                .reshape(grid.shape) for leg in (0, 1)]

    def _lookup_around(self, leg: int, x: float, y: float, radius: float) -> float:
        return 0.0 if self.dist is None else self.grid.window_min(self.dist[leg], x, y, radius)

    def travel(self, leg: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Lower bound on the horizontal distance a foot of ``leg`` at (x, y) still travels."""
        g = self.goal_feet[leg]
        d = np.maximum(np.hypot(x - g.x, y - g.y) - self.tol_xy, 0.0)
        if self.dist is not None:
            r, c = self.grid.cells(x, y)
            d = np.maximum(d, self.dist[leg][r, c])
        return d

    def turn(self, leg: int, yaw: np.ndarray) -> np.ndarray:
        return np.maximum(self.turn_exact(leg, yaw) - self.tol_yaw, 0.0)

    def travel_exact(self, leg: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Lower bound on the travel of a foot that must end exactly on its goal foot (the closing step's)."""
        g = self.goal_feet[leg]
        return np.maximum(np.hypot(x - g.x, y - g.y), self.travel(leg, x, y))

    def turn_exact(self, leg: int, yaw: np.ndarray) -> np.ndarray:
        return np.abs(wrap_angle(self.goal_feet[leg].yaw - yaw))

    def estimate(self, ctx, leg, x, y, z, yaw, stance=None):
        if self._kernel_args is None:
            val = self.estimate_reference(ctx, leg, x, y, z, yaw, stance)
        else:
            st = stance if stance is not None else FootPose(other(leg), 0.0, 0.0)
            val = informed_heuristic_kernel.admissible(
                np.ascontiguousarray(x, np.float64), np.ascontiguousarray(y, np.float64),
                np.ascontiguousarray(yaw, np.float64), int(leg), float(st.x), float(st.y), float(st.yaw),
                stance is not None, *self._kernel_args)
        self._last = (x, y, yaw, leg, val)
        return val

    def _pack(self) -> None:
        """The kernel's arguments for this request (what ``estimate_reference`` reads, as arrays)."""
        b = self.bound
        goal = np.array([[g.x, g.y, g.yaw] for g in self.goal_feet], np.float64)
        tab = self.table
        if tab is not None:
            sp = tab.spec
            tab_args = np.array([tab.counts.shape[1], tab.half, sp.res, sp.bins, sp.tol_xy, sp.tol_yaw, tab.reach,
                                 tab.turn, tab.edge, tab.back], np.float64)
            flat, lat_args = self._flat_with_lattice()
            tab_args = np.concatenate([tab_args, lat_args])
        else:
            tab_args, flat = np.zeros(36), np.zeros(1, np.uint8)
        use_grid = self.dist is not None
        d0 = self.dist[0] if use_grid else np.zeros((1, 1))
        d1 = self.dist[1] if use_grid else np.zeros((1, 1))
        grid = np.array([self.grid.origin[0], self.grid.origin[1], self.grid.res], np.float64)
        self._kernel_args = (goal, float(self.tol_xy), float(self.tol_yaw),
                             np.array([b.per_step, b.per_metre, b.per_radian, self.scale], np.float64),
                             np.array([self.swing_reach, self.swing_turn, self.own_turn], np.float64),
                             tab is not None, flat, tab_args,
                             use_grid, np.ascontiguousarray(d0, np.float64), np.ascontiguousarray(d1, np.float64),
                             grid, float(self.unreachable_cost))

    def estimate_reference(self, ctx, leg, x, y, z, yaw, stance=None):
        """The same bound in numpy (the compiled kernel is checked against it)."""
        b = self.bound
        d_foot, t_foot = self.travel(leg, x, y), self.turn(leg, yaw)
        if stance is not None:
            o = other(leg)
            d_st = float(self.travel(o, np.array([stance.x]), np.array([stance.y]))[0])
            t_st = float(self.turn(o, np.array([stance.yaw]))[0])
            n = self.steps(leg, x, y, yaw, stance.x, stance.y, stance.yaw, d_foot, t_foot, d_st, t_st)
            # the closing step puts one foot exactly on its goal foot: that foot's tolerance is not free
            e_st = float(self.travel_exact(o, np.array([stance.x]), np.array([stance.y]))[0])
            u_st = float(self.turn_exact(o, np.array([stance.yaw]))[0])
            motion = np.minimum(b.per_metre * (self.travel_exact(leg, x, y) + d_st)
                                + b.per_radian * (self.turn_exact(leg, yaw) + t_st),
                                b.per_metre * (d_foot + e_st) + b.per_radian * (t_foot + u_st))
        else:
            d_st, t_st = 0.0, 0.0
            n = self.steps(leg, x, y, yaw, 0.0, 0.0, 0.0, d_foot, t_foot, 0.0, 0.0, has_stance=False)
            motion = b.per_metre * d_foot + b.per_radian * t_foot
        val = self.scale * (b.per_step * n + motion)
        if self.dist is not None:
            val = np.where(np.isfinite(d_foot) & math.isfinite(d_st), val, self.unreachable_cost)
        return val

    def shaping(self, ctx, leg, x, y, z, yaw, stance=None):
        """How much the guide's estimate exceeds the admissible one (epsilon > 1 only), or None without a guide."""
        if not self.use_guide:
            return None
        last = self._last
        if last is not None and last[0] is x and last[1] is y and last[2] is yaw and last[3] == leg:
            h = last[4]
        else:
            h = self.estimate(ctx, leg, x, y, z, yaw, stance)
        return np.maximum(self.guide.estimate(ctx, leg, x, y, z, yaw, stance) - h, 0.0)


PLUGINS = [InformedHeuristic]
