"""The traversability layer a body path is found on: the elevation map in coarse cells, each with the level the
feet walk at, free, blocked or unknown, and what it costs per metre to cross.

A cell is a square block of whole map cells (``cell_size`` rounded to the map's resolution), so its statistics
are exact over the map cells it holds; cells off the map are unknown. A cell's *level* is its highest known
height: the top the feet stand on, so a gap narrower than a cell (between stepping stones) does not count. Two
neighbouring cells whose levels differ by more than ``max_step_height`` are not joined (the body path's A*
checks it per edge); a cell cannot be entered when
- too little of it is top: under ``TOP_SHARE`` of its known map cells lie within ``max_step_height`` of its
  highest one (a post, a wall's edge, a kerb too high to step up), or
- too steep: the mean tilt of its top's normals exceeds ``max_slope``, or
- within ``clearance`` (the feet's margin) of an obstacle that rises more than ``max_step_height`` above it:
  such a cell, or the high side of a level change (a wall; not the low side, so a path may keep to the edge of a
  drop or cross stepping stones over a pit), or
- within ``body_clearance`` (the upper body's half width, ``upper_body/size/y`` / 2) of an obstacle that rises
  more than ``body_height`` (``upper_body/min_height``) above it: what the planner's upper-body check refuses
  (a wall beside the path; a hurdle the feet step over is lower).
A cell is *known* when at least ``KNOWN_SHARE`` of its map cells are. Known free cells cost 1 per metre; unknown
cells, which may hold anything walkable (a goal may lie beyond the map), cost ``1 + unknown_cost``; free cells
within twice the clearance of an obstacle cost up to ``NEAR_COST`` more, so the path keeps off walls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from common.pluginlib.params import ParameterSet
from services.planner.heuristic import body_path_kernel
from services.planner.heuristic.cell_grid import CellGrid, neighbour_offsets, offset_pairs

KNOWN_SHARE = 0.5  # of a cell's map cells with a height, for the cell to count as mapped
TOP_SHARE = 0.3  # of a cell's known map cells on its top, for feet to stand in it
NEAR_COST = 1.0  # extra cost per metre right at the clearance, falling to 0 at twice the clearance


@dataclass(frozen=True)
class BodyLimits:
    """What the robot's body can cross: the parameter set's ``body_path/*`` (defaults from the robot's limits)."""

    cell_size: float = 0.1
    max_slope: float = 0.35
    max_step_height: float = 0.2
    unknown_cost: float = 1.0
    clearance: float = 0.25
    body_clearance: float = 0.0
    body_height: float = math.inf

    @classmethod
    def from_params(cls, p: ParameterSet) -> BodyLimits:
        return cls(cell_size=p.get_float("body_path/cell_size", 0.1),
                   max_slope=p.get_float("body_path/max_slope", p.get_float("max_pitch", 0.35)),
                   max_step_height=p.get_float("body_path/max_step_height", p.get_float("max_step_height", 0.2)),
                   unknown_cost=p.get_float("body_path/unknown_cost", 1.0),
                   clearance=p.get_float("body_path/clearance", 0.25),
                   body_clearance=0.5 * p.get_float("upper_body/size/y", 1.1),
                   body_height=p.get_float("upper_body/min_height", 0.6))


@dataclass(frozen=True)
class Traversability:
    """Per cell of ``grid``: the level (NaN: nothing known), whether known, blocked, whether it cannot be entered
    for itself (``core``: too little top, too steep), the cost per metre of crossing it (inf where blocked), and
    the largest level change between neighbours the body path crosses (``max_dz``)."""

    grid: CellGrid
    height: np.ndarray
    known: np.ndarray
    core: np.ndarray
    blocked: np.ndarray
    cost: np.ndarray
    unknown_cost: float
    max_dz: float

    def clear_round(self, r: int, c: int, radius: float) -> None:
        """Lift the clearance margin within ``radius`` of a cell (the robot stands there, or means to): cells
        blocked only for being near an obstacle become free there, cells that cannot be entered stay."""
        k = int(math.ceil(radius / self.grid.res))
        h, w = self.blocked.shape
        rr, cc = np.mgrid[max(0, r - k):min(h, r + k + 1), max(0, c - k):min(w, c + k + 1)]
        near = ((rr - r) ** 2 + (cc - c) ** 2 <= k * k) & self.blocked[rr, cc] & ~self.core[rr, cc]
        rows, cols = rr[near], cc[near]
        self.blocked[rows, cols] = False
        self.cost[rows, cols] = np.where(self.known[rows, cols], 1.0, 1.0 + self.unknown_cost) + NEAR_COST


def aligned_grid(terrain: Any, bounds: tuple[float, float, float, float], cell_size: float) -> tuple[CellGrid, int]:
    """The grid over ``bounds`` (x0, x1, y0, y1) whose cells are blocks of ``k`` whole map cells, aligned with
    the map's cells (a map-less grid starts at ``bounds``), and ``k``."""
    res = float(terrain.resolution) if terrain is not None else cell_size
    k = max(1, int(round(cell_size / res)))
    side = k * res
    ox, oy = terrain.origin if terrain is not None else (bounds[0], bounds[2])
    c0, r0 = math.floor((bounds[0] - ox) / side), math.floor((bounds[2] - oy) / side)
    c1, r1 = math.ceil((bounds[1] - ox) / side), math.ceil((bounds[3] - oy) / side)
    return CellGrid((ox + c0 * side, oy + r0 * side), (max(1, r1 - r0), max(1, c1 - c0)), side), k


def _first_cell(terrain: Any, grid: CellGrid) -> tuple[int, int]:
    """The map row and column where the grid's cell (0, 0) starts."""
    res = float(terrain.resolution)
    return (int(round((grid.origin[1] - terrain.origin[1]) / res)),
            int(round((grid.origin[0] - terrain.origin[0]) / res)))


def block_stats_reference(height: np.ndarray, up: np.ndarray, r_first: int, c_first: int, k: int, h: int, w: int,
                          max_dz: float) -> tuple[np.ndarray, ...]:
    """``body_path_kernel.block_stats`` in numpy: the blocks wholly on the map reshaped and reduced."""
    H, W = height.shape
    n, share = np.zeros((h, w)), np.zeros((h, w))
    lo, hi = np.full((h, w), np.inf), np.full((h, w), -np.inf)
    nz = np.ones((h, w))
    gc0, gr0 = max(0, math.ceil(-c_first / k)), max(0, math.ceil(-r_first / k))
    gc1, gr1 = min(w, (W - c_first) // k), min(h, (H - r_first) // k)
    if gc1 <= gc0 or gr1 <= gr0:
        return n, lo, hi, share, nz
    mr0, mc0 = r_first + gr0 * k, c_first + gc0 * k
    bh, bw = gr1 - gr0, gc1 - gc0
    z = height[mr0:mr0 + bh * k, mc0:mc0 + bw * k].astype(np.float64)
    u = np.abs(up[mr0:mr0 + bh * k, mc0:mc0 + bw * k]).astype(np.float64)
    known = np.isfinite(z)
    u = np.where(np.isfinite(u), u, 1.0)
    shape, sl = (bh, k, bw, k), (slice(gr0, gr1), slice(gc0, gc1))
    cnt = known.reshape(shape).sum(axis=(1, 3))
    top_z = np.where(known, z, -np.inf).reshape(shape).max(axis=(1, 3))
    on_top = known & (z >= np.repeat(np.repeat(top_z, k, axis=0), k, axis=1) - max_dz)
    tops = on_top.reshape(shape).sum(axis=(1, 3))
    n[sl] = cnt
    lo[sl] = np.where(known, z, np.inf).reshape(shape).min(axis=(1, 3))
    hi[sl] = top_z
    with np.errstate(invalid="ignore", divide="ignore"):
        share[sl] = np.where(cnt > 0, tops / cnt, 0.0)
        nz[sl] = np.where(tops > 0, np.where(on_top, u, 0.0).reshape(shape).sum(axis=(1, 3)) / tops, 1.0)
    return n, lo, hi, share, nz


def _blocks(terrain: Any, grid: CellGrid, k: int, max_dz: float) -> tuple[np.ndarray, ...]:
    """Per cell: known map cells, their lowest and highest height, the share on top and the top's normal z."""
    h, w = grid.shape
    if terrain is None:
        return np.zeros((h, w)), np.full((h, w), np.inf), np.full((h, w), -np.inf), np.zeros((h, w)), \
            np.ones((h, w))
    r_first, c_first = _first_cell(terrain, grid)
    stats = body_path_kernel.block_stats(terrain.height, terrain.normal[:, :, 2], r_first, c_first, k, h, w, max_dz)
    memory = getattr(terrain, "memory", None)
    return stats if memory is None else _remembered(stats, memory, grid, k, float(terrain.resolution))


def _remembered(stats: tuple[np.ndarray, ...], memory: Any, grid: CellGrid, k: int,
                res: float) -> tuple[np.ndarray, ...]:
    """``_blocks``' statistics with the cells the map knows nothing of taken from its ground memory
    (common.terrain.ground_memory: what the rolling window showed there before it moved on); a remembered cell
    counts as all top (the memory keeps no per-map-cell heights), so only its level, slope and known share say."""
    n, lo, hi, share, nz = stats
    empty = n == 0
    if not empty.any():
        return stats
    x, y = grid.centres()
    m_share, m_lo, m_hi, m_nz = memory.blocks_at(x[empty], y[empty], res)
    got = m_share > 0
    where = tuple(a[got] for a in np.nonzero(empty))
    n, lo, hi, share, nz = (a.copy() for a in stats)
    n[where] = m_share[got] * k * k
    lo[where], hi[where] = m_lo[got], m_hi[got]
    share[where], nz[where] = 1.0, m_nz[got]
    return n, lo, hi, share, nz


def _disc(radius_cells: float) -> np.ndarray:
    r = int(math.floor(radius_cells))
    i, j = np.mgrid[-r:r + 1, -r:r + 1]
    return i * i + j * j <= radius_cells * radius_cells + 1e-9


def disc_filter(values: np.ndarray, radius_cells: float, highest: bool) -> np.ndarray:
    """``ndimage.maximum_filter`` (``highest``) or ``minimum_filter`` of ``values`` over the disc footprint
    ``_disc(radius_cells)``, outside the grid taken as -inf (+inf for the minimum), computed as the extreme over the
    disc's rows: the disc is the union of the centred rectangles of half height ``i`` and half width
    ``floor(sqrt(r² - i²))``, each a separable filter (several times faster than the footprint's own)."""
    r = int(math.floor(radius_cells))
    pick, fill = (np.maximum, -np.inf) if highest else (np.minimum, np.inf)
    run = ndimage.maximum_filter if highest else ndimage.minimum_filter
    out = None
    last = -1
    for i in range(r, -1, -1):
        half = int(math.floor(math.sqrt(max(radius_cells * radius_cells + 1e-9 - i * i, 0.0))))
        if half == last:
            continue
        last = half
        part = run(values, size=(2 * i + 1, 2 * half + 1), mode="constant", cval=fill)
        out = part if out is None else pick(out, part)
    return out


def _near_above(obstacle: np.ndarray, some: np.ndarray, level: np.ndarray, hi: np.ndarray, radius_cells: float,
                rise: float) -> np.ndarray:
    """Cells with an obstacle cell within ``radius_cells`` whose top rises more than ``rise`` above their level
    (above the lowest level round them, for a cell with nothing known)."""
    radius_cells -= 1e-9
    if not obstacle.any() or _disc(radius_cells).size <= 1:
        return np.zeros(obstacle.shape, bool)
    top = disc_filter(np.where(obstacle, hi, -np.inf), radius_cells, True)
    floor = disc_filter(np.where(some, hi, np.inf), radius_cells, False)
    with np.errstate(invalid="ignore"):
        return top > np.where(some, level, floor) + rise


def traversability(terrain: Any, bounds: tuple[float, float, float, float], limits: BodyLimits) -> Traversability:
    """The traversability layer over ``bounds`` (x0, x1, y0, y1) of ``terrain`` (None: all unknown)."""
    grid, k = aligned_grid(terrain, bounds, limits.cell_size)
    dz = limits.max_step_height
    n, lo, hi, share, nz = _blocks(terrain, grid, k, dz)
    known, some = n >= KNOWN_SHARE * k * k, n > 0
    level = np.where(some, hi, np.nan)
    core = some & ((share < TOP_SHARE) | (np.arccos(np.clip(nz, -1.0, 1.0)) > limits.max_slope))
    obstacle = core.copy()
    for di, dj in neighbour_offsets(1.5):  # the high side of a level change no step climbs
        a, b = offset_pairs(grid.shape, di, dj)
        with np.errstate(invalid="ignore"):
            obstacle[a] |= level[a] - level[b] > dz
            obstacle[b] |= level[b] - level[a] > dz
    under = _near_above(obstacle, some, level, hi, limits.clearance / grid.res, dz)
    if limits.body_clearance > limits.clearance and math.isfinite(limits.body_height):
        under |= _near_above(obstacle, some, level, hi, limits.body_clearance / grid.res, limits.body_height)
    blocked = core | under
    wall = ndimage.distance_transform_edt(~under) * grid.res + limits.clearance if under.any() else \
        np.full(grid.shape, np.inf)
    near = np.clip((2.0 * limits.clearance - wall) / max(limits.clearance, 1e-9), 0.0, 1.0) * NEAR_COST
    cost = np.where(known, 1.0, 1.0 + limits.unknown_cost) + near
    cost = np.where(blocked, np.inf, cost)
    return Traversability(grid, level, known, core, blocked, cost, limits.unknown_cost, dz)
