"""The one swing-clearance rule: the map under the swinging sole, with unknown cells as obstacles, and the apex a
swing needs to clear it. The in-search swing limit (``StepDynamicsPostProcess``, the compiled search) and the
final swing planner (``SweptSoleSwing``) both read it, so a step the search keeps is one the planner can clear.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.model.geometry import wrap_angle
from services.planner.core.state import clamp
from services.planner.heuristic import block_kernel
from services.planner.plugins import swing_kernel

#: swing samples at most this far apart (m, any point of the sole); the sole is read grown by half of it
SAMPLE_SPACING = 0.02


@dataclass
class ClearanceGrid:
    """The map as the swing rule reads it (``swing_kernel``): ``near`` the map's heights, unknown cells counting as
    high as the highest known ground within half a sole length to a sole length (+inf with none); ``bound`` the
    same dilated so that one read at a point of the sole's long axis bounds its part of the sole (None where only
    ``sole_tops`` is wanted)."""

    near: np.ndarray
    bound: np.ndarray | None
    origin: tuple[float, float]
    res: float
    foot: tuple[float, float]
    ds: float = SAMPLE_SPACING

    @property
    def half(self) -> float:
        return axis_half(self.foot, self.ds)

    def covers(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether every sole centred within the box ``lo``..``hi`` lies on the grid."""
        r = math.hypot(*self.foot) + self.ds
        top = (self.origin[0] + self.near.shape[1] * self.res, self.origin[1] + self.near.shape[0] * self.res)
        return bool(lo[0] - r >= self.origin[0] and lo[1] - r >= self.origin[1] and hi[0] + r <= top[0]
                    and hi[1] + r <= top[1])

    def tops(self, x0: float, y0: float, yaw0: float, x1: float, y1: float, yaw1: float) -> np.ndarray:
        """The highest terrain under the sole at each sample of the swing (``swing_kernel.sole_tops``)."""
        return swing_kernel.sole_tops(self.near, self.origin[0], self.origin[1], self.res, self.ds, self.foot[0],
                                      self.foot[1], float(x0), float(y0), float(yaw0), float(x1), float(y1),
                                      float(yaw1))

    def within(self, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray, yaw1: np.ndarray,
               limit: np.ndarray) -> np.ndarray:
        """Whether each swing's terrain stays at or below ``limit`` (``swing_kernel.swept_within``)."""
        return swing_kernel.swept_within(self.bound, self.near, self.origin[0], self.origin[1], self.res, self.ds,
                                         self.half, self.foot[0], self.foot[1], float(x0), float(y0), float(yaw0),
                                         _f(x1), _f(y1), _f(yaw1), _f(limit))

    def swept_bound(self, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray,
                    yaw1: np.ndarray) -> np.ndarray:
        """A bound on each swing's highest terrain (``swing_kernel.swept_bound``)."""
        return swing_kernel.swept_bound(self.bound, self.origin[0], self.origin[1], self.res, self.ds, self.half,
                                        self.foot[0], self.foot[1], float(x0), float(y0), float(yaw0), _f(x1),
                                        _f(y1), _f(yaw1))


def _f(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float64)


def axis_half(foot: tuple[float, float], ds: float = SAMPLE_SPACING) -> float:
    """How far from the centre the outer axis points sit: each of the ``AXIS_POINTS`` owns an equal part of the
    sole grown by ``ds / 2``."""
    m = swing_kernel.AXIS_POINTS
    return (0.5 * foot[0] + 0.5 * ds) * (m - 1) / m


def part_reach(foot: tuple[float, float], ds: float = SAMPLE_SPACING) -> float:
    """The radius round an axis point that covers its part of the grown sole."""
    m = swing_kernel.AXIS_POINTS
    return math.hypot((0.5 * foot[0] + 0.5 * ds) / m, 0.5 * foot[1] + 0.5 * ds)


def block_reach_max(a: np.ndarray, k: int) -> np.ndarray:
    """The highest value of ``a`` over the 3 x 3 blocks of ``k`` x ``k`` cells round each cell's block: a bound on
    the highest value within ``k`` cells of it, in two passes (compiled: ``block_kernel.block_reach_max``, equal
    to ``block_reach_max_reference``)."""
    return block_kernel.block_reach_max(np.ascontiguousarray(a), int(k))


def block_reach_max_reference(a: np.ndarray, k: int) -> np.ndarray:
    """``block_reach_max`` in numpy passes."""
    h, w = a.shape
    hb, wb = -(-h // k), -(-w // k)
    pad = np.full((hb * k, wb * k), -np.inf, a.dtype)
    pad[:h, :w] = a
    blocks = np.pad(pad.reshape(hb, k, wb, k).max(axis=(1, 3)), 1, mode="edge")
    wide = np.maximum(np.maximum(blocks[:-2], blocks[1:-1]), blocks[2:])
    wide = np.maximum(np.maximum(wide[:, :-2], wide[:, 1:-1]), wide[:, 2:])
    return np.repeat(np.repeat(wide, k, axis=0), k, axis=1)[:h, :w]


def clearance_grid(terrain: Any, lo: tuple[float, float], hi: tuple[float, float], foot: tuple[float, float],
                   with_bound: bool = True) -> ClearanceGrid:
    """The ``ClearanceGrid`` of ``terrain`` for sole centres within the box ``lo``..``hi`` (world x, y)."""
    res = float(terrain.resolution)
    ku = max(1, int(math.ceil(0.5 * foot[0] / res)))
    kd = int(math.ceil(part_reach(foot) / res)) + 1
    pad = math.hypot(foot[0], foot[1]) + SAMPLE_SPACING + (2 * ku + 2 * kd + 2) * res
    hgt = terrain.height
    c0 = max(0, int((lo[0] - pad - terrain.origin[0]) / res))
    r0 = max(0, int((lo[1] - pad - terrain.origin[1]) / res))
    c1 = min(hgt.shape[1], max(c0 + 1, int((hi[0] + pad - terrain.origin[0]) / res) + 1))
    r1 = min(hgt.shape[0], max(r0 + 1, int((hi[1] + pad - terrain.origin[1]) / res) + 1))
    c0, r0 = min(c0, c1 - 1), min(r0, r1 - 1)
    crop = np.asarray(hgt[r0:r1, c0:c1], np.float32)
    known = np.isfinite(crop)
    near = crop
    if not known.all():
        reach = block_reach_max(np.where(known, crop, np.float32(-np.inf)), ku)
        near = np.where(known, crop, np.where(np.isfinite(reach), reach, np.float32(np.inf)))
    near = np.ascontiguousarray(near, np.float32)
    bound = block_reach_max(near, kd) if with_bound else None
    origin = (terrain.origin[0] + c0 * res, terrain.origin[1] + r0 * res)
    return ClearanceGrid(near, bound, origin, res, foot)


def required_apex(top: np.ndarray | float, z0: np.ndarray | float, z1: np.ndarray | float,
                  clearance: float) -> np.ndarray:
    """The apex over the higher foothold that clears ``top`` by ``clearance`` (+inf over unknown ground with no
    known ground near, -inf over nothing at all)."""
    return np.asarray(top, np.float64) - np.maximum(z0, z1) + clearance


def _grid_read(grid: np.ndarray, g: ClearanceGrid, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
    hh, ww = grid.shape
    inv = 1.0 / g.res
    col = clamp(np.floor((qx - g.origin[0]) * inv).astype(np.int64), 0, ww - 1)
    row = clamp(np.floor((qy - g.origin[1]) * inv).astype(np.int64), 0, hh - 1)
    return grid[row, col].astype(np.float64)


def _samples(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: float, y1: float,
             yaw1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dyaw = wrap_angle(yaw1 - yaw0)
    reach = math.hypot(0.5 * g.foot[0], 0.5 * g.foot[1]) + 0.5 * g.ds
    n = max(2, int(math.ceil((math.hypot(x1 - x0, y1 - y0) + abs(dyaw) * reach) / g.ds)) + 1)
    t = np.arange(n) / (n - 1)
    return x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, yaw0 + dyaw * t


def _box_top_at(g: ClearanceGrid, px: np.ndarray, py: np.ndarray, yaw: np.ndarray, grow: float) -> np.ndarray:
    lu, lv = 0.5 * g.foot[0] + grow, 0.5 * g.foot[1] + grow
    nu, nv = int(math.ceil(2 * lu / g.res)) + 1, int(math.ceil(2 * lv / g.res)) + 1
    u = -lu + 2 * lu * np.arange(nu) / (nu - 1)
    v = -lv + 2 * lv * np.arange(nv) / (nv - 1)
    uu, vv = (a.ravel() for a in np.meshgrid(u, v, indexing="ij"))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return _grid_read(g.near, g, px[:, None] + c * uu - s * vv, py[:, None] + s * uu + c * vv).max(axis=1)


def _box_tops(g: ClearanceGrid, px: np.ndarray, py: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """The sole's box inset by half a cell at the two ends (where the foot stands), grown by half a sample spacing
    between them."""
    out = _box_top_at(g, px, py, yaw, 0.5 * g.ds)
    ends = np.array([0, len(px) - 1])
    out[ends] = _box_top_at(g, px[ends], py[ends], yaw[ends], -0.5 * g.res)
    return out


def _bound_tops(g: ClearanceGrid, px: np.ndarray, py: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    m = swing_kernel.AXIS_POINTS
    u = -g.half + 2.0 * g.half * np.arange(m) / (m - 1)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return _grid_read(g.bound, g, px[:, None] + c * u, py[:, None] + s * u).max(axis=1)


def sole_tops_reference(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: float, y1: float,
                        yaw1: float) -> np.ndarray:
    """``swing_kernel.sole_tops`` in numpy."""
    return _box_tops(g, *_samples(g, x0, y0, yaw0, x1, y1, yaw1))


def swept_within_reference(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray,
                           yaw1: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``swing_kernel.swept_within`` in numpy: the whole box read at every sample."""
    return np.array([sole_tops_reference(g, x0, y0, yaw0, a, b, c).max() <= lim
                     for a, b, c, lim in zip(x1, y1, yaw1, limit)], bool)


def swept_bound_reference(g: ClearanceGrid, x0: float, y0: float, yaw0: float, x1: np.ndarray, y1: np.ndarray,
                          yaw1: np.ndarray) -> np.ndarray:
    """``swing_kernel.swept_bound`` in numpy."""
    return np.array([_bound_tops(g, *_samples(g, x0, y0, yaw0, a, b, c)).max() for a, b, c in zip(x1, y1, yaw1)])
