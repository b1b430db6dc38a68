"""Collision checks: the foot sole on an occupancy grid, the upper body, and the original's cell check."""
from __future__ import annotations

from typing import Any

import numpy as np

from common.model.geometry import wrap_angle
from common.pluginlib.params import ParameterSet
from services.planner.core.plugin_types import CollisionCheckPlugin, OccupancyGrid, PlanningContext, Robot
from services.planner.core.state import StepBatch
from services.planner.plugins import collision_kernel


def rectangle_samples(cx: np.ndarray, cy: np.ndarray, yaw: np.ndarray, size: tuple[float, float],
                      spacing: float, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) world x, y of a grid over N yawed rectangles, edges included, at most ``spacing`` apart
    (``box_offsets``, grown by ``margin``)."""
    u, v = box_offsets(size, spacing, margin)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return cx[:, None] + c * u[None, :] - s * v[None, :], cy[:, None] + s * u[None, :] + c * v[None, :]


def box_offsets(size: tuple[float, float], spacing: float, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Sample offsets (u, v), in the box's frame, of a box of ``size`` grown by ``margin`` on every side: the bare
    box's grid (edges included, at most ``spacing`` apart) plus a row and a column of samples at the grown edges, so that a grown box
    found clear is clear at every sample of the bare one too (a grid of its own could pass between a thin post's
    samples that the bare grid hits)."""
    axes = []
    for half, n in ((0.5 * size[0], max(2, int(np.ceil(size[0] / spacing)) + 1)),
                    (0.5 * size[1], max(2, int(np.ceil(size[1] / spacing)) + 1))):
        a = np.linspace(-half, half, n)
        axes.append(np.concatenate([[-half - margin], a, [half + margin]]) if margin > 0 else a)
    u, v = np.meshgrid(axes[0], axes[1], indexing="ij")
    return np.ascontiguousarray(u.ravel()), np.ascontiguousarray(v.ravel())


def boxes_clear_reference(terrain: Any, cx: np.ndarray, cy: np.ndarray, yaw: np.ndarray, u: np.ndarray, v: np.ndarray,
                          limit: np.ndarray, ex: np.ndarray = collision_kernel.NO_EXCLUSION) -> np.ndarray:
    """``collision_kernel.box_clear`` in numpy: per box (centre cx, cy, heading yaw), no terrain
    (``ElevationMap.heights_at``) above its ``limit`` at any sample (offsets u, v in the box's frame) outside the
    box ``ex``."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px, py = cx[:, None] + c * u - s * v, cy[:, None] + s * u + c * v
    h = terrain.heights_at(np.column_stack([px.ravel(), py.ravel()])).reshape(px.shape)
    if ex[3] >= 0.0:
        ec, es = np.cos(ex[2]), np.sin(ex[2])
        du, dv = px - ex[0], py - ex[1]
        h = np.where((np.abs(ec * du + es * dv) <= ex[3]) & (np.abs(-es * du + ec * dv) <= ex[4]), -np.inf, h)
    with np.errstate(invalid="ignore"):
        return ~(h > np.asarray(limit)[:, None]).any(axis=1)


class _FootGridCheck:
    """What the checks of the landing foot against the foot-level occupancy grid share: every step is free
    without one, and where the swing started does not matter (a mixin, so a plugin's described types stay its
    own)."""

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def free(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        grid = ctx.occupancy.get("foot")
        if grid is None:
            return np.ones(len(batch), bool)
        return self.free_on(grid, batch)

    def free_on(self, grid: OccupancyGrid, batch: StepBatch) -> np.ndarray:
        """(N,) bool: each step of ``batch`` is clear of ``grid``."""
        raise NotImplementedError


class FootCollisionCheck(_FootGridCheck, CollisionCheckPlugin):
    """The sole rectangle must not touch an occupied cell of the foot-level grid (no grid: free).

    Compiled search: restated in ``search/fused_expand._grids_clear``; a change to this rule goes there too.
    """

    lookup_name = "foot_collision_check"

    def configure(self, params: ParameterSet) -> None:
        self.size = (params.get_float("foot/size/x", 0.26), params.get_float("foot/size/y", 0.14))
        self.outside = bool(self.setting(params, "outside_occupied", False))

    def free_on(self, grid: OccupancyGrid, batch: StepBatch) -> np.ndarray:
        px, py = rectangle_samples(batch.x, batch.y, batch.yaw, self.size, grid.resolution)
        hit = grid.occupied_at(px.ravel(), py.ravel(), self.outside).reshape(px.shape)
        return ~hit.any(axis=1)


class OccupancyGridCollisionCheck(_FootGridCheck, CollisionCheckPlugin):
    """The original's grid-map check: the cell under the foot centre is free; outside the grid is not.

    Compiled search: restated in ``search/fused_expand._grids_clear``; a change to this rule goes there too.
    """

    lookup_name = "occupancy_grid_collision_check"

    def free_on(self, grid: OccupancyGrid, batch: StepBatch) -> np.ndarray:
        return ~grid.occupied_at(batch.x, batch.y, True)


class UpperBodyCollisionCheck(CollisionCheckPlugin):
    """The upper-body box, centred between the feet with the wrap-safe mean yaw, must be clear.

    Against the body-level occupancy grid when there is one, else against the terrain: nothing inside the
    box footprint may rise more than ``min_height`` above the feet. Plans keep ``upper_body/margin`` round the
    box (``free``); a re-check against a newer map tests the bare box (``recheck_free``), so a wall that a new
    scan shows a few centimetres nearer does not refuse a queued step planned beside it. Against the terrain, a
    step from the request's start stance is checked bare, and without the map inside the box the body fills now
    (one cell wider): the body stands there, so what the map holds there is the sensor's error at a wall's face,
    and a robot that a newer map shows a cell into a wall still has a first step away from it. Every later step
    is checked on the whole map, as a re-check from a later stance checks it.

    Compiled search: calls ``plugins/collision_kernel.box_clear`` too (one copy of the arithmetic).
    """

    lookup_name = "upper_body_collision_check"

    def configure(self, params: ParameterSet) -> None:
        self.size = (params.get_float("upper_body/size/x", 0.7), params.get_float("upper_body/size/y", 1.1))
        self.shift = (params.get_float("upper_body/origin_shift/x", -0.1),
                      params.get_float("upper_body/origin_shift/y", 0.0))
        self.min_height = float(self.setting(params, "min_height", params.get_float("upper_body/min_height", 0.6)))
        self.spacing = float(self.setting(params, "spacing", 0.1))
        m = Robot.from_params(params).upper_body_margin
        self.margin = m
        self.planning_size = (self.size[0] + 2 * m, self.size[1] + 2 * m)

    def prepare(self, ctx: PlanningContext) -> None:
        """The terrain bounds ``box_clear`` reads, over the part of the map a box between two feet on this request's
        lattice can reach (``_cover``: where its centres lie): a body lower than the map's height range (a small
        robot's) would otherwise pay for the whole map's bounds on every request."""
        t = ctx.terrain
        self._flat, self._cover, self._whole, self._start = True, None, False, None
        if t is None or ctx.mode == "2d":
            return
        self._now = self._body_at(ctx.start)
        self._start = _poses(ctx.start)
        lat, grow = ctx.lattice, float(np.hypot(*self.shift))
        self._cover = (lat.ix0 * lat.cell - grow, (lat.ix0 + lat.width - 1) * lat.cell + grow,
                       lat.iy0 * lat.cell - grow, (lat.iy0 + lat.height - 1) * lat.cell + grow)
        self._bounds(t, self._cover)

    def _bounds(self, t: Any, cover: tuple[float, float, float, float] | None) -> None:
        """The bounds of the map window boxes centred within ``cover`` (x0, x1, y0, y1; None: the whole map) read."""
        height, self._origin = self._window(t, cover)
        self._flat = True
        if np.isfinite(height).any():
            self._flat = float(np.nanmax(height) - np.nanmin(height)) < self.min_height
        if not self._flat:
            self._hpad = np.pad(np.asarray(height, np.float64), 1, constant_values=np.nan)
            self._ex = self._body_box(t.resolution)
            self._bmax = collision_kernel.cell_block_max(self._hpad)
            self._u, self._v = box_offsets(self.size, self.spacing, self.margin)
            self._wmax, self._reach = collision_kernel.box_window_max(self._bmax, self._u, self._v, 1.0 / t.resolution)
            self._bu, self._bv = box_offsets(self.size, self.spacing)  # bounded by the grown box's ``_wmax`` too

    def _body_at(self, feet: Any) -> tuple[float, float, float] | None:
        """(x, y, yaw) of the bare box over a stance (None without one), placed as for a step."""
        if feet is None:
            return None
        a, b = feet.left.pose, feet.right.pose
        x, y, yaw = self._centre(np.array([a.x]), np.array([a.y]), np.array([a.yaw]), np.array([b.x]),
                                 np.array([b.y]), np.array([b.yaw]))
        return float(x[0]), float(y[0]), float(yaw[0])

    def _centre(self, ax: np.ndarray, ay: np.ndarray, ayaw: np.ndarray, bx: np.ndarray, by: np.ndarray,
                byaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, yaw) of the box between two feet: their mid-point shifted by ``upper_body/origin_shift`` along the
        wrap-safe mean yaw."""
        yaw = ayaw + 0.5 * wrap_angle(byaw - ayaw)
        c, s = np.cos(yaw), np.sin(yaw)
        return (0.5 * (ax + bx) + c * self.shift[0] - s * self.shift[1],
                0.5 * (ay + by) + s * self.shift[0] + c * self.shift[1], yaw)

    def _body_box(self, res: float) -> np.ndarray:
        """``box_clear``'s ``ex``: the box the robot's body fills at the request's start, one cell wider (none
        without a start)."""
        if getattr(self, "_now", None) is None:
            return collision_kernel.NO_EXCLUSION
        x, y, yaw = self._now
        return np.array([x, y, yaw, 0.5 * self.size[0] + res, 0.5 * self.size[1] + res])

    def _window(self, t: Any, cover: tuple[float, float, float, float] | None) -> tuple[np.ndarray, tuple[float, float]]:
        """(heights, origin) of the map cells any sample of a box centred within ``cover`` can read (bilinear
        neighbours included: its samples lie within half its diagonal of the centre); the whole map for None. Past
        the map's edge the window ends where the map does."""
        res = t.resolution
        h, w = t.height.shape
        if cover is None:
            return t.height, (t.origin[0], t.origin[1])
        reach = 0.5 * float(np.hypot(*self.planning_size)) + 3.0 * res
        x0, x1, y0, y1 = cover[0] - reach, cover[1] + reach, cover[2] - reach, cover[3] + reach
        c0 = min(max(int(np.floor((x0 - t.origin[0]) / res)), 0), w)
        c1 = min(max(int(np.ceil((x1 - t.origin[0]) / res)) + 1, c0), w)
        r0 = min(max(int(np.floor((y0 - t.origin[1]) / res)), 0), h)
        r1 = min(max(int(np.ceil((y1 - t.origin[1]) / res)) + 1, r0), h)
        return t.height[r0:r1, c0:c1], (t.origin[0] + c0 * res, t.origin[1] + r0 * res)

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def free(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        return self._clear(ctx, batch, bare=False)

    def recheck_free(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        return self._clear(ctx, batch, bare=True)

    def _clear(self, ctx: PlanningContext, batch: StepBatch, bare: bool) -> np.ndarray:
        """The box (bare, or grown by the planning margin) clear for each step of ``batch``."""
        grid = ctx.occupancy.get("body")
        st = batch.stance
        cx, cy, yaw = self._centre(np.asarray(st.x, float), np.asarray(st.y, float), np.asarray(st.yaw, float),
                                   batch.x, batch.y, batch.yaw)
        if grid is not None:
            px, py = rectangle_samples(cx, cy, yaw, self.size, self.spacing, 0.0 if bare else self.margin)
            return ~grid.occupied_at(px.ravel(), py.ravel(), False).reshape(px.shape).any(axis=1)
        t = ctx.terrain
        if self._cover is not None and len(cx) and not self._whole:
            x0, x1, y0, y1 = self._cover
            if not (cx.min() >= x0 and cx.max() <= x1 and cy.min() >= y0 and cy.max() <= y1):
                self._whole = True  # a step off the request's lattice (a plan check): the whole map's bounds
                self._bounds(t, None)
        if self._flat:
            return np.ones(len(batch), bool)
        first = _poses_of(batch) == self._start
        u, v = (self._bu, self._bv) if bare or first else (self._u, self._v)
        ex = self._ex if first else collision_kernel.NO_EXCLUSION
        limit = np.ascontiguousarray(0.5 * (batch.z + st.z) + self.min_height, np.float64)
        return collision_kernel.box_clear(self._hpad, self._bmax, self._wmax, self._reach, 1.0 / t.resolution,
                                          self._origin[0], self._origin[1], np.ascontiguousarray(cx, np.float64),
                                          np.ascontiguousarray(cy, np.float64), np.ascontiguousarray(yaw, np.float64),
                                          u, v, limit, ex)


def _poses(feet: Any) -> frozenset | None:
    """The (x, y, yaw) of both feet of a stance (None without one), to know a step from it."""
    if feet is None:
        return None
    return frozenset((float(f.pose.x), float(f.pose.y), float(f.pose.yaw)) for f in (feet.left, feet.right))


def _poses_of(batch: StepBatch) -> frozenset:
    """``_poses`` of the stance a batch of steps is taken from: its stance foot and the foot that moves."""
    return frozenset((float(f.x), float(f.y), float(f.yaw)) for f in (batch.stance, batch.before))


PLUGINS = [FootCollisionCheck, OccupancyGridCollisionCheck, UpperBodyCollisionCheck]
