"""The coarse grid both terrain-aware cost-to-go pieces compute distances on, the guide's and the admissible
heuristic's: where its cells lie, the graph of cells one step can join, and a distance looked up per cell."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from services.planner.core.state import clamp

#: ``link(a, b, di, dj)``: for the cells ``a`` and the cells ``b`` (slices of the grid, ``b`` offset from ``a``
#: by ``di`` rows and ``dj`` columns), which pairs are joined and the lengths of the joined ones
Link = Callable[[tuple[slice, slice], tuple[slice, slice], int, int], tuple[np.ndarray, np.ndarray]]


def neighbour_offsets(radius_cells: float, primitive: bool = False) -> list[tuple[int, int]]:
    """Half of the neighbour offsets within ``radius_cells`` (the graph is undirected); ``primitive`` keeps one
    offset per direction, the shortest (a longer one is a chain of it)."""
    r = int(math.floor(radius_cells))
    return [(di, dj) for di in range(0, r + 1) for dj in range(-r, r + 1)
            if (di, dj) > (0, 0) and di * di + dj * dj <= radius_cells * radius_cells
            and (not primitive or math.gcd(di, abs(dj)) == 1)]


def offset_pairs(shape: tuple[int, int], di: int, dj: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Slices ``a`` and ``b`` of a grid of ``shape`` such that ``grid[b]`` holds, cell for cell, the neighbours
    ``di`` rows and ``dj`` columns on from ``grid[a]``."""
    h, w = shape
    return ((slice(0, h - di), slice(max(0, -dj), w - max(0, dj))),
            (slice(di, h), slice(max(0, dj), w - max(0, -dj))))


@dataclass(frozen=True)
class CellGrid:
    """Square cells of side ``res``, ``shape`` (rows, columns) of them, cell (0, 0)'s lower-left corner at ``origin``."""

    origin: tuple[float, float]
    shape: tuple[int, int]
    res: float

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y of every cell's centre, each of the grid's shape."""
        h, w = self.shape
        return np.meshgrid(self.origin[0] + (np.arange(w) + 0.5) * self.res,
                           self.origin[1] + (np.arange(h) + 0.5) * self.res)

    def cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of the cell each point lies in, points off the grid taken to its nearest edge cell."""
        h, w = self.shape
        c = clamp(np.floor((x - self.origin[0]) / self.res).astype(np.int64), 0, w - 1)
        r = clamp(np.floor((y - self.origin[1]) / self.res).astype(np.int64), 0, h - 1)
        return r, c

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """``cells`` of one point in plain floats (called per expansion, where numpy's overhead would show)."""
        h, w = self.shape
        return (min(max(math.floor((y - self.origin[1]) / self.res), 0), h - 1),
                min(max(math.floor((x - self.origin[0]) / self.res), 0), w - 1))

    def window_min(self, dist: np.ndarray, x: float, y: float, radius: float) -> float:
        """The least of ``dist`` (a value per cell) over the cells within ``radius`` of (x, y), by whole cells."""
        h, w = self.shape
        r, c = self.cell(x, y)
        k = int(math.ceil(radius / self.res))
        win = dist[max(0, r - k):min(h, r + k + 1), max(0, c - k):min(w, c + k + 1)]
        return float(win.min()) if win.size else float("inf")

    def graph(self, offsets: Iterable[tuple[int, int]], link: Link) -> csr_matrix:
        """The undirected graph over the cells (node ``row * columns + column``) with the edges ``link`` joins
        at each of ``offsets``, weighted by the lengths it gives."""
        h, w = self.shape
        idx = np.arange(h * w).reshape(h, w)
        rows, cols, weights = [], [], []
        for di, dj in offsets:
            a, b = offset_pairs(self.shape, di, dj)
            joined, length = link(a, b, di, dj)
            rows.append(idx[a][joined])
            cols.append(idx[b][joined])
            weights.append(length)
        r = np.concatenate(rows).astype(np.int32)
        c = np.concatenate(cols).astype(np.int32)
        return coo_matrix((np.concatenate(weights), (r, c)), shape=(h * w, h * w)).tocsr()
