"""Reachability checks: the step polygon with yaw, height and tilt limits, and the rotate-translate-rotate policy."""
from __future__ import annotations

import numpy as np

from common.pluginlib.params import ParameterSet
from common.terrain.terrain_map import points_in_polygon
from services.planner.core.plugin_types import PlanningContext, ReachabilityPlugin
from services.planner.core.state import StepBatch, clamp
from services.planner.plugins.state_generators import step_polygon, yaw_limits


def distance_to_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) distance of points to the polygon's boundary."""
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :]
    p = np.stack([x, y], axis=1)[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    d = p - (a + t[..., None] * ab)
    return np.sqrt((d * d).sum(-1)).min(axis=1)


def in_step_polygon(dx: np.ndarray, dy: np.ndarray, poly: np.ndarray, tolerance: float) -> np.ndarray:
    """Inside the polygon or within ``tolerance`` of it (the lattice rounds steps by up to half a cell)."""
    inside = points_in_polygon(dx, dy, poly)
    out = ~inside
    if out.any():
        near = np.zeros_like(inside)
        near[out] = distance_to_polygon(dx[out], dy[out], poly) <= tolerance
        inside = inside | near
    return inside


class PolygonRaster:
    """A boolean raster of the polygon grown by ``tolerance``, for constant-time point tests."""

    def __init__(self, poly: np.ndarray, tolerance: float, resolution: float = 0.0025):
        self.res = resolution
        lo = poly.min(axis=0) - tolerance - 2 * resolution
        hi = poly.max(axis=0) + tolerance + 2 * resolution
        self.origin = lo
        nx, ny = (np.ceil((hi - lo) / resolution).astype(int) + 1)
        gx = lo[0] + (np.arange(nx) + 0.5) * resolution
        gy = lo[1] + (np.arange(ny) + 0.5) * resolution
        px, py = (a.ravel() for a in np.meshgrid(gx, gy, indexing="ij"))
        self.grid = in_step_polygon(px, py, poly, tolerance).reshape(nx, ny)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        i = np.floor((x - self.origin[0]) / self.res).astype(np.int64)
        j = np.floor((y - self.origin[1]) / self.res).astype(np.int64)
        nx, ny = self.grid.shape
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return inside & self.grid[clamp(i, 0, nx - 1), clamp(j, 0, ny - 1)]


class ReachabilityPolygon(ReachabilityPlugin):
    """The original's reachability polygon, plus the yaw range, max step height and roll/pitch limits.

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "reachability_polygon"

    def configure(self, params: ParameterSet) -> None:
        self.poly = step_polygon(params)
        self.yaw_lo, self.yaw_hi = yaw_limits(params)
        cell = params.get_float("collision_check/cell_size", 0.02)
        self.tolerance = float(self.setting(params, "tolerance", 0.75 * cell))
        self.max_dz = params.get_float("max_step_height", 0.20)
        self.max_roll = params.get_float("max_roll", 0.35)
        self.max_pitch = params.get_float("max_pitch", 0.35)
        self.yaw_tol = 1e-6
        key = (self.poly.tobytes(), self.tolerance)
        if getattr(self, "_raster_key", None) != key:
            self._raster_key = key
            self.raster = PolygonRaster(self.poly, self.tolerance)

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def reachable(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        ok = ((batch.dyaw >= self.yaw_lo - self.yaw_tol) & (batch.dyaw <= self.yaw_hi + self.yaw_tol)
              & (np.abs(batch.dz) <= self.max_dz)
              & (np.abs(batch.roll) <= self.max_roll) & (np.abs(batch.pitch) <= self.max_pitch))
        return ok & self.raster.contains(batch.dx, batch.dy)


class RotateTranslateRotate(ReachabilityPlugin):
    """A policy that allows a step to rotate or to translate (forward/back or sideways), never both at once.

    Added to a set it turns omnidirectional plans into rotate-translate-rotate ones (the paper's Fig. 7).

    Compiled search: restated in ``search/fused_expand._rtr``; a change to this rule goes there too.
    """

    lookup_name = "rotate_translate_rotate"
    terrain_free = True

    def configure(self, params: ParameterSet) -> None:
        self.sep = params.get_float("foot/separation", 0.22)
        cell = params.get_float("collision_check/cell_size", 0.02)
        self.tol = float(self.setting(params, "tolerance", cell))
        self.max_rot_shift = float(self.setting(params, "max_rotation_shift", 0.05))
        self.yaw_eps = 1e-3

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def reachable(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        lateral = np.abs(batch.dy - self.sep)
        forward = np.abs(batch.dx)
        turning = np.abs(batch.dyaw) > self.yaw_eps
        translate = ~turning & ((forward <= self.tol) | (lateral <= self.tol))
        rotate = turning & (forward <= self.max_rot_shift) & (lateral <= self.tol)
        return translate | rotate


PLUGINS = [ReachabilityPolygon, RotateTranslateRotate]
