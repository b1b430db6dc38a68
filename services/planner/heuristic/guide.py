"""A fast, not admissible cost-to-go guide over the terrain, which orders the search while epsilon > 1.

It overestimates on purpose (it counts the steps still needed generously and pulls the robot to face its
path), which finds good first plans in a few expansions; the admissible heuristic stays apart for the proof.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import ndimage

from common.model.errors import ErrorCode
from common.model.geometry import wrap_angle
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import PlanningContext, PlanningFailure
from services.planner.core.state import clamp, other
from services.planner.heuristic import grid_distance_kernel, guide_graph, guide_kernel
from services.planner.heuristic.cell_grid import CellGrid
from services.planner.heuristic.footholds import could_stand


def _carrot_ahead(dist: np.ndarray, pred: np.ndarray, lookahead: float, start: np.ndarray | None = None) -> np.ndarray:
    """(N,) the node ``lookahead`` metres further along each node's shortest path (itself at the goal or off it),
    walked on from ``start`` (nodes at most that far along each path: a shorter lookahead's answer); compiled:
    ``grid_distance_kernel.carrot_ahead``, equal to ``_carrot_ahead_reference``."""
    ahead = np.arange(len(dist), dtype=np.int64) if start is None else np.array(start, np.int64)
    return grid_distance_kernel.carrot_ahead(np.ascontiguousarray(dist, np.float64),
                                             np.ascontiguousarray(pred, np.int64), float(lookahead), ahead)


def _carrot_ahead_reference(dist: np.ndarray, pred: np.ndarray, lookahead: float,
                            start: np.ndarray | None = None) -> np.ndarray:
    """``_carrot_ahead`` in numpy (up to 64 links along each path)."""
    ahead = np.arange(len(dist)) if start is None else start
    finite = np.where(np.isfinite(dist), dist, -np.inf)
    for _ in range(64):
        nxt = pred[ahead]
        with np.errstate(invalid="ignore"):
            move = (nxt >= 0) & (finite - finite[ahead] < lookahead)
        if not move.any():
            break
        ahead = np.where(move, nxt, ahead)
    return ahead


def _carrot_heading(dist: np.ndarray, pred: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                    lookahead: float) -> np.ndarray:
    """(N,) heading from each node to the node ``lookahead`` metres further along its shortest path (NaN if none)."""
    n = len(dist)
    ahead = _carrot_ahead(dist, pred, lookahead)
    heading = np.arctan2(cy[ahead] - cy, cx[ahead] - cx)
    return np.where((ahead != np.arange(n)) & np.isfinite(dist), heading, np.nan)


def standable_bearing(bearing: np.ndarray, normal: np.ndarray, max_pitch: float, max_roll: float) -> np.ndarray:
    """Each bearing turned the least a sole must turn to stand within ``max_pitch`` and ``max_roll`` on ground of
    unit ``normal`` (N, 3) (NaN bearings stay NaN; flat enough ground, or ground too steep at any heading, keeps
    its bearing).

    The sole's pitch is atan(tan(slope) cos(phi)) and its roll asin(sin(slope) sin(phi)), phi its heading off the
    fall line (``align_soles``): on a slope over ``max_pitch`` it must face at least acos(tan(max_pitch) /
    tan(slope)) off the fall line, over ``max_roll`` at most asin(sin(max_roll) / sin(slope)); the bearing is
    turned to 0.1 rad inside a limit that binds. A bearing within 0.15 rad of the fall line turns to the left of it, so
    noisy normals on one ramp pull one way."""
    nx, ny, nz = normal[:, 0], normal[:, 1], normal[:, 2]
    horiz = np.hypot(nx, ny)
    with np.errstate(invalid="ignore", divide="ignore"):
        tan_s = horiz / nz
        lo = np.arccos(np.clip(math.tan(max_pitch) / tan_s, 0.0, 1.0))
        hi = np.arcsin(np.clip(math.sin(max_roll) / horiz, 0.0, 1.0))
        fall = np.arctan2(ny, nx)
        off = wrap_angle(bearing - fall)
        line = np.where(off > 0.5 * math.pi, off - math.pi, np.where(off <= -0.5 * math.pi, off + math.pi, off))
        # aim a tenth of a radian inside the range (normals vary, and the feet turn by whole yaw bins)
        mid, feasible = 0.5 * (lo + hi), lo <= hi
        lo = np.where(lo > 0.0, np.minimum(lo + 0.1, mid), lo)
        hi = np.where(hi < 0.5 * math.pi, np.maximum(hi - 0.1, mid), hi)
        u = np.abs(line)
        side = np.where((line < 0.0) & ~((u < lo) & (u < 0.15)), -1.0, 1.0)
        turn = side * np.clip(u, lo, hi) - line
        fix = np.isfinite(bearing) & np.isfinite(tan_s) & (nz > 0) & feasible & (turn != 0.0)
    return np.where(fix, wrap_angle(bearing + turn), bearing)


def require_connected(ctx: PlanningContext, lookup_around: Callable[[int, float, float, float], float]) -> None:
    """NO_SOLUTION unless both start feet reach the goal in a distance grid (``lookup_around(leg, x, y, r)``)."""
    for leg in (0, 1):
        f = ctx.start[("left", "right")[leg]].pose
        if not np.isfinite(lookup_around(leg, f.x, f.y, 0.5)):
            raise PlanningFailure(ErrorCode.NO_SOLUTION,
                                  "the goal is not connected to the start over traversable terrain "
                                  "(every route needs a step higher than max_step_height, crosses an obstacle or "
                                  "crosses ground not mapped enough to stand on)")


def clearance(grid: Any, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance from each point's cell to the nearest occupied cell of an occupancy ``grid`` (inf off the grid,
    without one, or when nothing is occupied)."""
    if grid is None or not grid.occupied.any():
        return np.full(len(x), np.inf)
    dist = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution
    h, w = dist.shape
    c = np.floor((x - grid.origin[0]) / grid.resolution).astype(np.int64)
    r = np.floor((y - grid.origin[1]) / grid.resolution).astype(np.int64)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    return np.where(inside, dist[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)], np.inf)


def clear_of(grid: Any, x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """Points farther than ``radius`` from every occupied cell of an occupancy ``grid`` (all, without one)."""
    return clearance(grid, x, y) > radius


class TerrainGuide:
    """The planner's former informed estimate, kept as a guide for the inflated-epsilon phases (not admissible).

    Its grid also answers NO_SOLUTION early when start and goal are not connected over foothold cells (a sole fits
    there at some heading with at most ``max_unknown`` of its samples unknown: ``footholds``) whose sampled
    heights differ by at most the max step height.

    Compiled search: ``estimate`` is ``heuristic/guide_kernel.guide`` in both searches (one copy); the other foot's
    term (``_distance``, ``_stance_turn``) is restated in ``search/fused_expand._guide_other``.

    Cost-to-go over the terrain's traversable cells, computed once per request.

    A coarse grid (``resolution``, by default from the sole's width) samples the map; two known cells up to ``edge_length`` apart are linked
    when their heights differ by at most the max step height (in 2D mode: when neither is occupied). Each link
    is longer by how much slower the robot walks where the terrain crowds its upper body (``_narrow_factor``),
    so the path keeps to the middle of corridors and swings wide round corners. A Dijkstra from each goal
    foot gives path lengths D. Both feet still have to get to their goal feet and headings; a step moves one
    foot at most 2 * max_step and turns it at most the yaw range, so with D = D(foot) + D(stance) and T the
    two feet's remaining turns, h = scale * (distance_cost / 2 * D + step_cost * (max(D / (2 max_step),
    T / max_turn) + steps that remain at least)) + diff_angle_cost * T, plus, when ``heading_cost`` > 0, a
    pull to face the point ``heading_distance`` ahead on the shortest path while the goal is farther than
    that (on ground steeper than the robot's pitch or roll limit, the heading a sole can stand at there:
    ``_on_slopes``). There T counts rotate-translate-rotate turns (face the path, then turn with it to the goal
    heading), so turning towards the goal heading before the path does gains nothing (walking forward is the
    robot's fast gait; these terms are not admissible and only shape the search).

    A request that carries a body path (``StepPlanRequest.body_path``, from ``planner/body_path``) makes links off
    it longer (``_off_path``: up to ``1 + body_path_weight`` beyond twice ``body_path_width``), so the guide, and
    with it the search while epsilon > 1, follows the body path; the admissible heuristic ignores it.
    """

    def __init__(self, setting: Callable[[ParameterSet, str, Any], Any]):
        self.setting = setting

    def configure(self, params: ParameterSet) -> None:
        # by default the grid follows the robot: cells of 4/7 of the sole's width, links of 0.8 of its longest step
        # and at least three cells (so they run in 16 directions): atlas 0.08 m and 0.30 m, a kid-sized robot's
        # 0.07 m sole and 0.15 m step 0.04 m and 0.12 m
        self.res = float(self.setting(params, "resolution", round(params.get_float("foot/size/y", 0.14) * 4 / 7, 4)))
        self.edge = float(self.setting(params, "edge_length", round(max(0.8 * max(params.get_floats("step_range/x")),
                                                                        3.0 * self.res), 4)))
        self.swing_clear = params.get_float("step/max_swing_height", 0.35) - 0.05
        self.max_dz = params.get_float("max_step_height", 0.20)
        self.max_pitch = params.get_float("max_pitch", 0.35)
        self.max_roll = params.get_float("max_roll", 0.35)
        xs = params.get_floats("step_range/x")
        self.step_cost = float(self.setting(params, "step_cost",
                                            params.get_float("const_step_cost_estimator/step_cost", 0.1)))
        self.dist_w = 0.5 * float(self.setting(params, "distance_cost", 1.0))
        self.max_step = float(self.setting(params, "max_step", max(xs)))
        lo, hi = params.get_floats("step_range/yaw", [-0.30, 0.40])
        self.max_turn = float(self.setting(params, "max_turn", hi - lo))
        self.angle_cost = float(self.setting(params, "diff_angle_cost",
                                             params.get_float("euclidean_step_cost_estimator/rotation_weight", 0.0)))
        self.scale = float(self.setting(params, "guide/scale", 1.0))
        self.heading_cost = float(self.setting(params, "heading_cost", 0.0))
        self.heading_near = float(self.setting(params, "heading_distance", 1.0))
        self.tol_xy = params.get_float("goal_tolerance/xy", 0.05)
        self.unreachable_cost = float(self.setting(params, "unreachable_cost", 1000.0))
        ys = params.get_floats("step_range/y")
        sep = params.get_float("foot/separation", 0.22)
        bx, by = params.get_float("upper_body/size/x", 0.7), params.get_float("upper_body/size/y", 1.1)
        self.body_half = 0.5 * by
        self.body_turn = max(math.hypot(0.5 * bx + abs(params.get_float("upper_body/origin_shift/x", -0.1)),
                                        0.5 * by + abs(params.get_float("upper_body/origin_shift/y", 0.0))),
                             self.body_half + 1e-6)
        self.body_min = params.get_float("upper_body/min_height", 0.6)
        self.foot = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
        self.max_unknown = params.get_float("foot_contact_support/max_unknown", 0.25)
        n = params.get("foot_contact_support/samples", [6, 4])
        self.sole_samples = (int(n[0]), int(n[1]))
        self.narrow_factor = min(max(1.0, max(xs) / max(max(ys) - sep, 1e-3)), 4.0)  # capped: a robot that hardly sidesteps still gets a sane path
        self.path_weight = float(self.setting(params, "body_path_weight", 1.0))
        self.path_width = float(self.setting(params, "body_path_width", 0.5))

    def prepare(self, ctx: PlanningContext) -> None:
        lat = ctx.lattice
        x0, y0 = lat.ix0 * lat.cell, lat.iy0 * lat.cell
        w = max(2, int(math.ceil(lat.width * lat.cell / self.res)) + 1)
        h = max(2, int(math.ceil(lat.height * lat.cell / self.res)) + 1)
        self.grid = CellGrid((x0 - 0.5 * self.res, y0 - 0.5 * self.res), (h, w), self.res)
        # the cells' centres, counted from the lattice's first cell (the terrain is sampled exactly there)
        gx, gy = np.meshgrid(x0 + np.arange(w) * self.res, y0 + np.arange(h) * self.res)
        heights, ok, room = self._sample(ctx, gx.ravel(), gy.ravel())
        heights, ok = heights.reshape(h, w), ok.reshape(h, w)
        slow = self._narrow_factor(self._body_room(ctx, heights, ok) if room is None else room.reshape(h, w))
        slow = slow * self._off_path(ctx.cache.get("body_path"))
        sources = [self._nearest_ok(ctx.goal_foot(leg).x, ctx.goal_foot(leg).y, ok) for leg in (0, 1)]
        if any(s is None for s in sources):
            raise PlanningFailure(ErrorCode.INVALID_GOAL, "the goal is not on traversable terrain")
        dist, pred = guide_graph.distances(self.grid, heights, ok, slow, sources, self.edge, self.max_dz,
                                           self.swing_clear)
        self.dist = [ndimage.minimum_filter(d.reshape(h, w), size=3, mode="nearest") for d in dist]
        self.heading = [_carrot_heading(d, p, gx.ravel(), gy.ravel(), self.heading_near).reshape(h, w)
                        for d, p in zip(dist, pred)] if self.heading_cost else None
        if self.heading is not None and ctx.terrain is not None and ctx.mode != "2d":
            self.heading = self._on_slopes(ctx, gx.ravel(), gy.ravel(), ok, dist, pred)
        self.goal_feet = ctx.goal_poses
        require_connected(ctx, self._lookup_around)

    def _on_slopes(self, ctx: PlanningContext, x: np.ndarray, y: np.ndarray, ok: np.ndarray, dist: np.ndarray,
                   pred: np.ndarray) -> list[np.ndarray]:
        """The carrot headings turned, on ground too steep to face down or up, to the nearest heading a sole stands
        at within the pitch and roll limits (``standable_bearing``). A cell before such ground (a step pair, half
        the heading distance or the heading distance on along its path) takes that ground's normal, so the pull
        turns the feet before the slope and keeps them turned over a short flat stretch between two slopes; a
        cell without a carrot heading gets the bearing to the goal foot turned so."""
        normal = np.full((len(x), 3), np.nan)
        flat_ok = ok.ravel()
        normal[flat_ok] = ctx.terrain.normals_at(np.column_stack([x[flat_ok], y[flat_ok]]))
        with np.errstate(invalid="ignore"):
            steep_here = np.abs(normal[:, 2]) < math.cos(min(self.max_pitch, self.max_roll))
        if not steep_here.any():
            return self.heading
        out = []
        for leg, heading in enumerate(self.heading):
            steep = steep_here
            g = ctx.goal_foot(leg)
            b = heading.ravel()
            b = np.where(np.isfinite(b), b, np.arctan2(g.y - y, g.x - x))
            use, ahead = normal.copy(), None
            for look in sorted({2.0 * self.max_step, 0.5 * self.heading_near, self.heading_near}):
                ahead = _carrot_ahead(dist[leg], pred[leg], look, ahead)
                take = ~steep & steep[ahead]
                use[take] = normal[ahead[take]]
                steep = steep | take
            turned = standable_bearing(b, use, self.max_pitch, self.max_roll)
            out.append(np.where(turned != b, turned, heading.ravel()).reshape(heading.shape))
        return out

    def _off_path(self, path: np.ndarray | None) -> np.ndarray | np.float64:
        """Per cell, how many times longer a link counts for being off the request's body path ((N, 2) x, y;
        None: 1 everywhere): 1 within ``body_path_width`` of it, rising to ``1 + body_path_weight`` at twice that
        distance, so the guide's distances lead along the path."""
        if path is None or len(path) == 0 or self.path_weight <= 0.0:
            return np.float64(1.0)
        pts = [path[:1]]
        for a, b in zip(path, path[1:]):
            n = max(1, int(math.ceil(np.hypot(*(b - a)) / (0.5 * self.res))))
            pts.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
        x, y = np.concatenate(pts).T
        (x0, y0), (h, w) = self.grid.origin, self.grid.shape
        inside = (x >= x0) & (x < x0 + w * self.res) & (y >= y0) & (y < y0 + h * self.res)
        if not inside.any():
            return np.float64(1.0)
        r, c = self.grid.cells(x[inside], y[inside])
        on = np.zeros(self.grid.shape, bool)
        on[r, c] = True
        dist = ndimage.distance_transform_edt(~on) * self.res
        return 1.0 + self.path_weight * np.clip(dist / self.path_width - 1.0, 0.0, 1.0)

    @property
    def origin(self) -> tuple[float, float]:
        """The lower-left corner of the guide's grid (the compiled search reads it)."""
        return self.grid.origin

    def _body_room(self, ctx: PlanningContext, heights: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Per cell, the distance to the nearest cell that blocks the upper body: one that rises more than
        ``upper_body/min_height`` above the lowest known ground within ``body_turn`` (inf: none)."""
        if ctx.terrain is None or self.body_half <= 0.0:
            return np.full(ok.shape, np.inf)
        k = 2 * int(math.ceil(self.body_turn / self.res)) + 1
        ground = ndimage.minimum_filter(np.where(ok, heights, np.inf), size=k, mode="nearest")
        with np.errstate(invalid="ignore"):
            blocks = ok & (heights - ground > self.body_min)
        if not blocks.any():
            return np.full(ok.shape, np.inf)
        return ndimage.distance_transform_edt(~blocks) * self.res

    def _narrow_factor(self, room: np.ndarray) -> np.ndarray:
        """Per cell, how many times slower the robot walks there, from its clearance ``room`` to what blocks the
        upper body: 1 where the body can turn (clearance at least its circumradius ``body_turn``),
        ``narrow_factor`` (forward over sideways reach) where it cannot even walk facing along the path
        (clearance under half its width: only a sidestepping body fits), linear between. So the path keeps to
        the middle of corridors and swings wide round corners, where a robot walking forward goes."""
        if self.narrow_factor <= 1.0 or self.body_half <= 0.0:
            return np.ones(room.shape)
        with np.errstate(invalid="ignore"):
            tight = np.clip((self.body_turn - room) / (self.body_turn - self.body_half), 0.0, 1.0)
        return 1.0 + (self.narrow_factor - 1.0) * np.nan_to_num(tight)

    def _sample(self, ctx: PlanningContext, x: np.ndarray,
                y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Per point: ground height, whether a foot may stand there, and (2D: from the body-level occupancy
        grid; None: work it out from the heights) the clearance to what blocks the upper body."""
        grid = ctx.occupancy.get("body")
        room = clearance(grid, x, y) if grid is not None else None
        if ctx.mode == "2d" or ctx.terrain is None:
            rb = ctx.robot
            body = max(0.0, 0.5 * rb.upper_body_size[1] - 0.5 * rb.separation)
            free = clear_of(ctx.occupancy.get("foot"), x, y, 0.5 * rb.foot_size[1])
            if room is None:
                room = np.full(len(x), np.inf)
            else:
                free &= room > body
            return np.zeros(len(x)), free, room
        z = ctx.terrain.heights_at(np.column_stack([x, y]))
        ok = np.isfinite(z)
        ok[ok] = could_stand(ctx.terrain, x[ok], y[ok], self.foot, self.max_unknown, self.sole_samples)
        return np.where(ok, z, 0.0), ok, room

    def _nearest_ok(self, x: float, y: float, ok: np.ndarray) -> int | None:
        h, w = ok.shape
        c = int(round((x - self.grid.origin[0]) / self.res - 0.5))
        r = int(round((y - self.grid.origin[1]) / self.res - 0.5))
        best = None
        for rad in range(0, 4):
            for rr in range(r - rad, r + rad + 1):
                for cc in range(c - rad, c + rad + 1):
                    if 0 <= rr < h and 0 <= cc < w and ok[rr, cc]:
                        d = (rr - r) ** 2 + (cc - c) ** 2
                        if best is None or d < best[0]:
                            best = (d, rr * w + cc)
            if best is not None:
                return best[1]
        return None

    def _lookup_around(self, leg: int, x: float, y: float, radius: float) -> float:
        return self.grid.window_min(self.dist[leg], x, y, radius)

    def _distance(self, leg: int, x: float, y: float) -> float:
        r, c = self.grid.cell(x, y)
        g = self.goal_feet[leg]
        return max(float(self.dist[leg][r, c]), math.hypot(x - g.x, y - g.y))

    def _bearing(self, leg: int, r: np.ndarray, c: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The carrot heading at cells (r, c), or the straight bearing to the goal foot where there is none."""
        g = self.goal_feet[leg]
        bearing = self.heading[leg][r, c]
        return np.where(np.isfinite(bearing), bearing, np.arctan2(g.y - y, g.x - x))

    def _turn_left(self, leg: int, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Turn a foot still makes, and how far it faces away from its path: far from the goal, turn to face the
        path, then turn with it to the goal heading (rotate-translate-rotate, so turning early gains nothing)."""
        g = self.goal_feet[leg]
        turn = np.abs(wrap_angle(g.yaw - yaw))
        if not self.heading_cost:
            return turn, np.zeros_like(turn)
        r, c = self.grid.cells(x, y)
        far = clamp(np.hypot(x - g.x, y - g.y) / self.heading_near - 0.5, 0.0, 1.0)
        bearing = self._bearing(leg, r, c, x, y)
        off = np.abs(wrap_angle(bearing - yaw))
        return turn + far * (off + np.abs(wrap_angle(g.yaw - bearing)) - turn), far * off

    def _stance_turn(self, leg: int, x: float, y: float, yaw: float) -> float:
        """``_turn_left`` of one foot in plain floats (once per expansion; numpy's overhead would cost 5%)."""
        def angle(a: float) -> float:
            return abs(wrap_angle(a))

        g = self.goal_feet[leg]
        turn = angle(g.yaw - yaw)
        if not self.heading_cost:
            return turn
        r, c = self.grid.cell(x, y)
        far = min(max(math.hypot(x - g.x, y - g.y) / self.heading_near - 0.5, 0.0), 1.0)
        bearing = float(self.heading[leg][r, c])
        if not math.isfinite(bearing):
            bearing = math.atan2(g.y - y, g.x - x)
        return turn + far * (angle(bearing - yaw) + angle(g.yaw - bearing) - turn)

    def estimate(self, ctx, leg, x, y, z, yaw, stance=None):
        g = ctx.goal_foot(leg)
        d_o, t_o = 0.0, 0.0
        if stance is not None:
            d_o = self._distance(other(leg), stance.x, stance.y)
            t_o = self._stance_turn(other(leg), stance.x, stance.y, stance.yaw)
        heading = self.heading[leg] if self.heading_cost else np.zeros((1, 1))
        k = np.array([self.scale, self.dist_w, self.step_cost, self.max_step, self.max_turn, self.angle_cost,
                      self.tol_xy, self.heading_cost, self.heading_near, self.unreachable_cost])
        ox, oy = self.grid.origin
        return guide_kernel.guide(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(y, np.float64),
                                  np.ascontiguousarray(yaw, np.float64), g.x, g.y, g.yaw, self.dist[leg], heading,
                                  bool(self.heading_cost), ox, oy, self.grid.res, d_o, t_o, stance is not None, k)

    def estimate_reference(self, ctx, leg, x, y, z, yaw, stance=None):
        """The same estimate in numpy (the compiled one is checked against it)."""
        r, c = self.grid.cells(x, y)
        g = ctx.goal_foot(leg)
        e = np.hypot(x - g.x, y - g.y)
        d = np.maximum(self.dist[leg][r, c], e)
        turn, off = self._turn_left(leg, x, y, yaw)
        if stance is not None:
            d = d + self._distance(other(leg), stance.x, stance.y)
            turn = turn + self._turn_left(other(leg), np.array([stance.x]), np.array([stance.y]),
                                          np.array([stance.yaw]))[0][0]
        else:
            d, turn = 2.0 * d, 2.0 * turn
        steps = np.maximum(d / (2.0 * self.max_step), turn / self.max_turn) + np.where(e > self.tol_xy, 2.0, 1.0)
        val = self.scale * (self.dist_w * d + self.step_cost * steps) + self.angle_cost * turn
        if self.heading_cost:
            val = val + self.heading_cost * off
        return np.where(np.isfinite(d), val, self.unreachable_cost)
