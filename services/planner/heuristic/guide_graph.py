"""The terrain guide's graph over its coarse grid, and the path lengths along it from the goal feet.

Two cells up to ``edge`` apart (one link per direction, the shortest) are linked when both are footholds, their
heights differ by at most the max step height and every cell the link passes over is low enough to swing a foot
over; a link is as long as it is times the mean slowness of its two cells. ``distances`` walks that graph
compiled (``grid_distance_kernel.guide_distances``); ``distances_reference`` builds it as a scipy graph and
searches it with scipy's Dijkstra, as the guide did before.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import dijkstra

from services.planner.heuristic import grid_distance_kernel
from services.planner.heuristic.cell_grid import CellGrid, neighbour_offsets


def links(res: float, edge: float) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, np.ndarray]:
    """Half of the link offsets of a grid of ``res`` cells (one per direction, up to ``edge``), each one's length
    per unit of slowness, and the cells each passes over (offsets from its first cell, ``n_mid`` of them)."""
    offsets = neighbour_offsets(edge / res, primitive=True)
    base = np.array([math.hypot(di, dj) * res * 0.5 for di, dj in offsets], np.float64)
    n_mid = np.array([max(abs(di), abs(dj)) - 1 for di, dj in offsets], np.int64)
    mids = np.zeros((len(offsets), max(int(n_mid.max(initial=0)), 1), 2), np.int64)
    for k, (di, dj) in enumerate(offsets):
        n = n_mid[k] + 1
        for m in range(1, n):
            mids[k, m - 1] = (int(round(m * di / n)), int(round(m * dj / n)))
    return offsets, base, mids, n_mid


def distances(grid: CellGrid, heights: np.ndarray, ok: np.ndarray, slow: np.ndarray, sources: list[int], edge: float,
              max_dz: float, swing_clear: float) -> tuple[np.ndarray, np.ndarray]:
    """(len(sources), N) path lengths from each of the flat cells ``sources`` over the guide's links, and each
    cell's predecessor on its shortest path (-9999: none), compiled (equal to ``distances_reference``)."""
    offsets, base, mids, n_mid = links(grid.res, edge)
    hc = np.ascontiguousarray(heights, np.float64)
    sc = np.ascontiguousarray(np.broadcast_to(slow, ok.shape), np.float64).copy()  # writable: the warm-up's type
    return grid_distance_kernel.guide_distances(hc, np.where(ok, hc, -np.inf), np.ascontiguousarray(ok), sc,
                                                np.array(offsets, np.int64).reshape(-1, 2), base, mids, n_mid,
                                                max_dz, swing_clear, np.array(sources, np.int64))


def distances_reference(grid: CellGrid, heights: np.ndarray, ok: np.ndarray, slow: np.ndarray, sources: list[int],
                        edge: float, max_dz: float, swing_clear: float) -> tuple[np.ndarray, np.ndarray]:
    """``distances`` with a scipy graph and search (the compiled one is checked against it)."""
    h, w = ok.shape
    tall = np.where(ok, heights, -np.inf)
    slow = np.broadcast_to(slow, ok.shape)

    def link(a: tuple[slice, slice], b: tuple[slice, slice], di: int, dj: int) -> tuple[np.ndarray, np.ndarray]:
        joined = ok[a] & ok[b] & (np.abs(heights[a] - heights[b]) <= max_dz)
        top = np.maximum(heights[a], heights[b]) + swing_clear
        n_mid = max(abs(di), abs(dj))
        for k in range(1, n_mid):  # the cells an edge passes over must be low enough to swing a foot over
            si, sj = int(round(k * di / n_mid)), int(round(k * dj / n_mid))
            mid = (slice(si, h - di + si), slice(max(0, -dj) + sj, w - max(0, dj) + sj))
            joined &= tall[mid] <= top
        return joined, math.hypot(di, dj) * grid.res * 0.5 * (slow[a][joined] + slow[b][joined])
    graph = grid.graph(neighbour_offsets(edge / grid.res, primitive=True), link)
    return dijkstra(graph, directed=False, indices=sources, return_predecessors=True)
