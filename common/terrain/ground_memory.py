"""A coarse memory of the ground a rolling map's window has left behind, for the body path.

A rolling map drops the cells that leave its window (grid_map's ``move()``); a body path planned later over that
ground sees it unknown and may lead back into a dead end the robot has already walked out of. The memory keeps,
per square cell of ``cell`` metres (10 cm by default, whole map cells), what the dropped map cells showed: the
highest and lowest height, how many map cells were known and their mean normal z. It is world-fixed, spans a
bounded square (``SIZE``) that re-centres on the window as the robot walks (cells beyond it are forgotten), so its
memory use is fixed however far the robot walks.

It is only ever read where the map itself knows nothing (``services/planner/heuristic/traversability``): the map
is newer wherever it has data. A memory cell that a move's leaving band wholly covers is overwritten, so a cell
that left, came back and left again says what the map showed the last time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.terrain.map_window import shift_grid

CELL = 0.1  # m: the memory's cell, the body path's default cell size
SIZE = 48.0  # m: the side of the square the memory spans (480 x 480 cells at CELL, about 3.7 MB)


@dataclass
class GroundMemory:
    """Per memory cell: ``top`` and ``low`` height (NaN: nothing remembered), ``known`` (map cells folded in) and
    ``nz`` (the sum of their normals' z); cell (0, 0)'s corner at ``origin``."""

    cell: float
    origin: tuple[float, float]
    top: np.ndarray
    low: np.ndarray
    known: np.ndarray
    nz: np.ndarray

    @classmethod
    def around(cls, x: float, y: float, resolution: float, size: float = SIZE, cell: float = CELL) -> GroundMemory:
        """An empty memory of ``size`` metres centred near (x, y), its cells whole map cells of ``resolution``."""
        side = max(1, round(cell / resolution)) * resolution
        n = max(1, math.ceil(size / side))
        origin = (math.floor((x - 0.5 * n * side) / side) * side, math.floor((y - 0.5 * n * side) / side) * side)
        return cls(side, origin, np.full((n, n), np.nan, np.float32), np.full((n, n), np.nan, np.float32),
                   np.zeros((n, n), np.float32), np.zeros((n, n), np.float32))

    def copy(self) -> GroundMemory:
        return GroundMemory(self.cell, self.origin, self.top.copy(), self.low.copy(), self.known.copy(),
                            self.nz.copy())

    @property
    def shape(self) -> tuple[int, int]:
        return self.top.shape

    def remember(self, m: Any, dr: int, dc: int) -> None:
        """Fold the cells of map ``m`` (an ElevationMap, not moved yet) that a move of its origin by (dr, dc) cells
        drops, then re-centre on the moved window."""
        h, w = m.shape
        leaving = np.zeros((h, w), bool)
        if dr > 0:
            leaving[:min(dr, h)] = True
        elif dr < 0:
            leaving[max(h + dr, 0):] = True
        if dc > 0:
            leaving[:, :min(dc, w)] = True
        elif dc < 0:
            leaving[:, max(w + dc, 0):] = True
        self.fold(m, leaving)
        res = m.resolution
        self.follow(m.origin[0] + (dc + 0.5 * w) * res, m.origin[1] + (dr + 0.5 * h) * res)

    def fold(self, m: Any, cells: np.ndarray) -> None:
        """Write the map cells where ``cells`` (a bool grid of the map's shape) is set into the memory: memory cells
        they wholly cover are overwritten, the others merged (highest top, lowest low, counts added)."""
        res, side = m.resolution, self.cell
        k = max(1, round(side / res))
        rows, cols = np.nonzero(cells)
        if not len(rows):
            return
        x = m.origin[0] + (cols + 0.5) * res
        y = m.origin[1] + (rows + 0.5) * res
        mr = np.floor((y - self.origin[1]) / side).astype(np.int64)
        mc = np.floor((x - self.origin[0]) / side).astype(np.int64)
        n = self.shape[0]
        inside = (mr >= 0) & (mr < n) & (mc >= 0) & (mc < n)
        rows, cols, mr, mc = rows[inside], cols[inside], mr[inside], mc[inside]
        flat = mr * n + mc
        covered = np.bincount(flat, minlength=n * n).reshape(n, n) >= k * k
        self.top[covered], self.low[covered] = np.nan, np.nan
        self.known[covered], self.nz[covered] = 0.0, 0.0
        z = m.height[rows, cols]
        ok = np.isfinite(z)
        flat, z = flat[ok], z[ok]
        nz = np.abs(m.normal[rows[ok], cols[ok], 2])
        nz = np.where(np.isfinite(nz), nz, 1.0)
        np.fmax.at(self.top.reshape(-1), flat, z)
        np.fmin.at(self.low.reshape(-1), flat, z)
        np.add.at(self.known.reshape(-1), flat, 1.0)
        np.add.at(self.nz.reshape(-1), flat, nz)

    def follow(self, x: float, y: float) -> None:
        """Re-centre on (x, y) in whole cells once it strays more than a quarter of the span from the centre;
        cells that leave are forgotten."""
        n, side = self.shape[0], self.cell
        cx, cy = self.origin[0] + 0.5 * n * side, self.origin[1] + 0.5 * n * side
        if max(abs(x - cx), abs(y - cy)) <= 0.25 * n * side:
            return
        dc, dr = round((x - cx) / side), round((y - cy) / side)
        for a, fill in ((self.top, np.nan), (self.low, np.nan), (self.known, 0.0), (self.nz, 0.0)):
            shift_grid(a, dr, dc, fill)
        self.origin = (self.origin[0] + dc * side, self.origin[1] + dr * side)

    def blocks_at(self, x: np.ndarray, y: np.ndarray, res: float) -> tuple[np.ndarray, ...]:
        """(known share, low, top, mean normal z) remembered at points (x, y), from the memory cell each lies in
        (share 0 and NaN heights off the memory or where nothing is remembered); ``res`` is the map's resolution."""
        n, side = self.shape[0], self.cell
        r = np.floor((np.asarray(y) - self.origin[1]) / side).astype(np.int64)
        c = np.floor((np.asarray(x) - self.origin[0]) / side).astype(np.int64)
        on = (r >= 0) & (r < n) & (c >= 0) & (c < n)
        r, c = np.where(on, r, 0), np.where(on, c, 0)
        cells = (side / res) ** 2
        known = np.where(on, self.known[r, c], 0.0)
        share = np.minimum(known / cells, 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            nz = np.where(known > 0, self.nz[r, c] / np.maximum(known, 1.0), 1.0)
        return (share, np.where(on, self.low[r, c], np.nan), np.where(on, self.top[r, c], np.nan), nz)
