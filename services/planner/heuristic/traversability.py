"""The traversability layer a body path is found on: the elevation map in coarse cells, each free, blocked or
unknown, and what it costs per metre to cross.

A cell is a square block of whole map cells (``cell_size`` rounded to the map's resolution), so its statistics
are exact over the map cells it holds; cells off the map are unknown. A cell is *blocked* when the robot's body
cannot cross it:
- a riser: its own known heights span more than ``max_step_height``, or its height differs by more than that
  from a known neighbour's (of the eight round it), or
- too steep: the mean tilt of its normals exceeds ``max_slope``, or
- within ``clearance`` of such a cell (the body's half width).
A cell is *known* when at least ``KNOWN_SHARE`` of its map cells are. Known free cells cost 1 per metre; unknown
cells, which may hold anything walkable (a goal may lie beyond the map), cost ``1 + unknown_cost``; free cells
within twice the clearance of a blocked one cost up to ``NEAR_COST`` more, so the path keeps off walls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from common.pluginlib.params import ParameterSet
from services.planner.heuristic.cell_grid import CellGrid, neighbour_offsets

KNOWN_SHARE = 0.5  # of a cell's map cells with a height, for the cell to count as mapped
NEAR_COST = 1.0  # extra cost per metre right at the clearance, falling to 0 at twice the clearance


@dataclass(frozen=True)
class BodyLimits:
    """What the robot's body can cross: the parameter set's ``body_path/*`` (defaults from the robot's limits)."""

    cell_size: float = 0.1
    max_slope: float = 0.35
    max_step_height: float = 0.2
    unknown_cost: float = 1.0
    clearance: float = 0.25

    @classmethod
    def from_params(cls, p: ParameterSet) -> BodyLimits:
        return cls(cell_size=p.get_float("body_path/cell_size", 0.1),
                   max_slope=p.get_float("body_path/max_slope", p.get_float("max_pitch", 0.35)),
                   max_step_height=p.get_float("body_path/max_step_height", p.get_float("max_step_height", 0.2)),
                   unknown_cost=p.get_float("body_path/unknown_cost", 1.0),
                   clearance=p.get_float("body_path/clearance", 0.25))


@dataclass(frozen=True)
class Traversability:
    """Per cell of ``grid``: mean height (NaN: unknown), whether known, blocked, a riser or slope itself
    (``core``), and the cost per metre of crossing it (inf where blocked)."""

    grid: CellGrid
    height: np.ndarray
    known: np.ndarray
    core: np.ndarray
    blocked: np.ndarray
    cost: np.ndarray
    unknown_cost: float

    def clear_round(self, r: int, c: int, radius: float) -> None:
        """Lift the clearance margin within ``radius`` of a cell (the robot stands there, or means to): cells
        blocked only for being near a riser become free there, risers themselves stay."""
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


def _blocks(terrain: Any, grid: CellGrid, k: int) -> tuple[np.ndarray, ...]:
    """Per cell: known map cells, their lowest, highest and mean height and mean normal z (0 where none)."""
    h, w = grid.shape
    n = np.zeros((h, w))
    lo, hi = np.full((h, w), np.inf), np.full((h, w), -np.inf)
    mean, nz = np.zeros((h, w)), np.ones((h, w))
    if terrain is None:
        return n, lo, hi, mean, nz
    res = float(terrain.resolution)
    H, W = terrain.height.shape
    c_first = int(round((grid.origin[0] - terrain.origin[0]) / res))
    r_first = int(round((grid.origin[1] - terrain.origin[1]) / res))
    # the cells that overlap the map, and the map cells they hold
    gc0, gr0 = max(0, math.ceil(-c_first / k)), max(0, math.ceil(-r_first / k))
    gc1, gr1 = min(w, (W - c_first) // k), min(h, (H - r_first) // k)
    if gc1 <= gc0 or gr1 <= gr0:
        return n, lo, hi, mean, nz
    mc0, mr0 = c_first + gc0 * k, r_first + gr0 * k
    bh, bw = gr1 - gr0, gc1 - gc0
    z = terrain.height[mr0:mr0 + bh * k, mc0:mc0 + bw * k].astype(np.float64)
    up = np.abs(terrain.normal[mr0:mr0 + bh * k, mc0:mc0 + bw * k, 2]).astype(np.float64)
    known = np.isfinite(z)
    up = np.where(known & np.isfinite(up), up, 1.0)
    shape = (bh, k, bw, k)
    sl = (slice(gr0, gr1), slice(gc0, gc1))
    n[sl] = known.reshape(shape).sum(axis=(1, 3))
    lo[sl] = np.where(known, z, np.inf).reshape(shape).min(axis=(1, 3))
    hi[sl] = np.where(known, z, -np.inf).reshape(shape).max(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean[sl] = np.where(known, z, 0.0).reshape(shape).sum(axis=(1, 3)) / n[sl]
        nz[sl] = np.where(known, up, 0.0).reshape(shape).sum(axis=(1, 3)) / n[sl]
    nz = np.where(n > 0, nz, 1.0)
    return n, lo, hi, np.where(n > 0, mean, np.nan), nz


def traversability(terrain: Any, bounds: tuple[float, float, float, float], limits: BodyLimits) -> Traversability:
    """The traversability layer over ``bounds`` (x0, x1, y0, y1) of ``terrain`` (None: all unknown)."""
    grid, k = aligned_grid(terrain, bounds, limits.cell_size)
    n, lo, hi, mean, nz = _blocks(terrain, grid, k)
    known = n >= KNOWN_SHARE * k * k
    some = n > 0
    with np.errstate(invalid="ignore"):
        core = (some & (hi - lo > limits.max_step_height)) | (known & (np.arccos(np.clip(nz, -1.0, 1.0))
                                                                       > limits.max_slope))
    h, w = grid.shape
    level = np.where(known, mean, np.nan)
    for di, dj in neighbour_offsets(1.5):  # a riser between two cells marks both
        a = (slice(0, h - di), slice(max(0, -dj), w - max(0, dj)))
        b = (slice(di, h), slice(max(0, dj), w - max(0, -dj)))
        with np.errstate(invalid="ignore"):
            rise = np.abs(level[a] - level[b]) > limits.max_step_height
        core[a] |= rise
        core[b] |= rise
    room = ndimage.distance_transform_edt(~core) * grid.res if core.any() else np.full((h, w), np.inf)
    blocked = core | (room < limits.clearance)
    near = np.clip((2.0 * limits.clearance - room) / max(limits.clearance, 1e-9), 0.0, 1.0) * NEAR_COST
    cost = np.where(known, 1.0, 1.0 + limits.unknown_cost) + near
    cost = np.where(blocked, np.inf, cost)
    return Traversability(grid, level, known, core, blocked, cost, limits.unknown_cost)
