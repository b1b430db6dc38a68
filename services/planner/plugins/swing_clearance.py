"""The one swing-clearance rule: the map under the swinging sole, with unknown cells as obstacles, and the apex a
swing needs to clear it. The in-search swing limit (``StepDynamicsPostProcess``, the compiled search) and the
final swing planner (``SweptSoleSwing``) both read it, so a step the search keeps is one the planner can clear.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from common.model.geometry import wrap_angle
from services.planner.core.state import clamp
from services.planner.plugins import swing_kernel

#: swing samples at most this far apart (m, any point of the sole's axis); the dilation covers half of it
SAMPLE_SPACING = 0.03


@dataclass
class ClearanceGrid:
    """The map dilated so that one read at a point of the sole's long axis bounds the terrain under its part of
    the sole: ``grid[r, c]`` is the highest terrain within reach of any point of the cell (unknown cells count
    as high as the highest known ground within a sole length, +inf with none)."""

    grid: np.ndarray
    origin: tuple[float, float]
    res: float
    half: float
    ds: float = SAMPLE_SPACING

    def tops(self, x0: float, y0: float, yaw0: float, x1: float, y1: float, yaw1: float) -> np.ndarray:
        """The highest terrain under the sole at each sample of the swing (``swing_kernel.sole_tops``)."""
        return swing_kernel.sole_tops(self.grid, self.origin[0], self.origin[1], self.res, self.ds, self.half,
                                      float(x0), float(y0), float(yaw0), float(x1), float(y1), float(yaw1))

    def swept_top(self, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray,
                  yaw1: np.ndarray) -> np.ndarray:
        """The highest terrain under the sole over each swing from one start (``swing_kernel.swept_top``)."""
        f = lambda a: np.ascontiguousarray(a, np.float64)
        return swing_kernel.swept_top(self.grid, self.origin[0], self.origin[1], self.res, self.ds, self.half,
                                      float(x0), float(y0), float(yaw0), f(x1), f(y1), f(yaw1))


def axis_half(foot_size: tuple[float, float]) -> float:
    """How far from the centre the outer axis points sit: each of the ``AXIS_POINTS`` owns an equal part of the sole."""
    m = swing_kernel.AXIS_POINTS
    return 0.5 * foot_size[0] * (m - 1) / m


def reach(foot_size: tuple[float, float], ds: float = SAMPLE_SPACING) -> float:
    """The radius round an axis point that covers its part of the sole, plus half a sample's move."""
    part = foot_size[0] / swing_kernel.AXIS_POINTS
    return math.hypot(0.5 * part, 0.5 * foot_size[1]) + 0.5 * ds


def clearance_grid(terrain: Any, lo: tuple[float, float], hi: tuple[float, float],
                   foot_size: tuple[float, float]) -> ClearanceGrid:
    """The ``ClearanceGrid`` of ``terrain`` for sole centres within the box ``lo``..``hi`` (world x, y)."""
    res = float(terrain.resolution)
    r = reach(foot_size)
    ku = max(1, int(math.ceil(foot_size[0] / res)))
    kd = int(math.ceil(r / res)) + 1
    pad = (ku + kd + 1) * res
    hgt = terrain.height
    c0 = max(0, int((lo[0] - pad - terrain.origin[0]) / res))
    r0 = max(0, int((lo[1] - pad - terrain.origin[1]) / res))
    c1 = min(hgt.shape[1], max(c0 + 1, int((hi[0] + pad - terrain.origin[0]) / res) + 1))
    r1 = min(hgt.shape[0], max(r0 + 1, int((hi[1] + pad - terrain.origin[1]) / res) + 1))
    c0, r0 = min(c0, c1 - 1), min(r0, r1 - 1)
    crop = np.asarray(hgt[r0:r1, c0:c1], np.float64)
    known = np.isfinite(crop)
    near = ndimage.maximum_filter(np.where(known, crop, -np.inf), size=2 * ku + 1, mode="nearest")
    filled = np.where(known, crop, np.where(np.isfinite(near), near, np.inf))
    d = np.arange(-kd, kd + 1)
    gap = np.maximum(np.abs(d) - 1, 0) * res
    foot = np.hypot(gap[:, None], gap[None, :]) <= r
    grid = ndimage.maximum_filter(filled, footprint=foot, mode="nearest").astype(np.float32)
    origin = (terrain.origin[0] + c0 * res, terrain.origin[1] + r0 * res)
    return ClearanceGrid(grid, origin, res, axis_half(foot_size))


def required_apex(top: np.ndarray | float, z0: np.ndarray | float, z1: np.ndarray | float,
                  clearance: float) -> np.ndarray:
    """The apex over the higher foothold that clears ``top`` by ``clearance`` (+inf over unknown ground with no
    known ground near, -inf over nothing at all)."""
    return np.asarray(top, np.float64) - np.maximum(z0, z1) + clearance


def _read(g: ClearanceGrid, px: np.ndarray, py: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    m = swing_kernel.AXIS_POINTS
    u = -g.half + 2.0 * g.half * np.arange(m) / (m - 1)
    qx = px[..., None] + np.cos(yaw)[..., None] * u
    qy = py[..., None] + np.sin(yaw)[..., None] * u
    hh, ww = g.grid.shape
    inv = 1.0 / g.res
    col = clamp(np.floor((qx - g.origin[0]) * inv).astype(np.int64), 0, ww - 1)
    row = clamp(np.floor((qy - g.origin[1]) * inv).astype(np.int64), 0, hh - 1)
    return g.grid[row, col].max(axis=-1).astype(np.float64)


def sole_tops_reference(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: float, y1: float,
                        yaw1: float) -> np.ndarray:
    """``swing_kernel.sole_tops`` in numpy."""
    dyaw = wrap_angle(yaw1 - yaw0)
    move = math.hypot(x1 - x0, y1 - y0) + abs(dyaw) * g.half
    n = max(2, int(math.ceil(move / g.ds)) + 1)
    t = np.arange(n) / (n - 1)
    return _read(g, x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, yaw0 + dyaw * t)


def swept_top_reference(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray,
                        yaw1: np.ndarray) -> np.ndarray:
    """``swing_kernel.swept_top`` in numpy."""
    return np.array([sole_tops_reference(g, x0, y0, yaw0, a, b, c).max() for a, b, c in zip(x1, y1, yaw1)])
