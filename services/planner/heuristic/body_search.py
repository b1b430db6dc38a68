"""The body path search on a traversability layer: the cheapest cell path between two cells (or, when the open
list empties, to the reached cell nearest the goal, IHMC's rule), straightened, and whether a cell's ground is
closed in. The kernels are in ``body_path_kernel.py``; their plain-Python references are here."""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from services.planner.heuristic import body_path_kernel
from services.planner.heuristic.traversability import Traversability

#: the most cells one straight stretch of a path may replace
MAX_SKIP = 80


@dataclass
class CellPath:
    """A search's answer: ``status`` 1 found, 0 no path (the open list emptied), -1 out of budget; the cell path
    (rows, cols) to the goal or to the reached cell nearest it, its cost, and the cells expanded."""

    status: int
    rows: np.ndarray
    cols: np.ndarray
    cost: float
    expansions: int


def _min_cost(layer: Traversability) -> float:
    free = np.isfinite(layer.cost)
    return float(layer.cost[free].min()) if free.any() else 1.0


def search(layer: Traversability, start: tuple[int, int], goal: tuple[int, int], max_expansions: int) -> CellPath:
    """The straightened cell path from ``start`` to ``goal`` (row, column) over the layer's free cells."""
    w = layer.cost.shape[1]
    s, t = start[0] * w + start[1], goal[0] * w + goal[1]
    status, g, parent, best, expansions = body_path_kernel.astar(layer.cost, layer.height, layer.max_dz, s, t,
                                                                 layer.grid.res, _min_cost(layer), max_expansions)
    end = t if status == 1 else best
    chain = [end]
    while parent[chain[-1]] >= 0:
        chain.append(int(parent[chain[-1]]))
    cells = np.array(chain[::-1], np.int64)
    rows, cols = cells // w, cells % w
    keep = body_path_kernel.shortcut(layer.cost, layer.height, layer.max_dz, rows, cols, g[cells], layer.grid.res,
                                     MAX_SKIP)
    return CellPath(int(status), rows[keep], cols[keep], float(g[end]), int(expansions))


def closed_in(layer: Traversability, cell: tuple[int, int]) -> bool:
    """Whether the free ground reachable from ``cell`` stays clear of the layer's border (nothing beyond the
    search area can join it)."""
    w = layer.cost.shape[1]
    _, g, _, _, _ = body_path_kernel.astar(layer.cost, layer.height, layer.max_dz, cell[0] * w + cell[1], -1,
                                           layer.grid.res, 1.0, layer.cost.size)
    reached = np.isfinite(g.reshape(layer.cost.shape))
    return not (reached[0].any() or reached[-1].any() or reached[:, 0].any() or reached[:, -1].any())


def astar_reference(cost: np.ndarray, level: np.ndarray, max_dz: float, start: int, goal: int, res: float,
                    min_cost: float, max_expansions: int) -> tuple[int, np.ndarray, np.ndarray, int, int]:
    """``body_path_kernel.astar`` with heapq: the same order (f, then cell), the same answer."""
    h, w = cost.shape
    flat = cost.ravel()
    top = level.ravel()
    g = np.full(h * w, np.inf)
    parent = np.full(h * w, -1, np.int64)
    closed = np.zeros(h * w, bool)
    gr, gc = divmod(goal, w) if goal >= 0 else (0, 0)
    g[start] = 0.0
    heap = [(0.0, start)]
    best, best_d, expansions, status = start, math.inf, 0, 0
    while heap:
        _f, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        ur, uc = divmod(u, w)
        if goal >= 0:
            d = math.hypot(ur - gr, uc - gc)
            if d < best_d:
                best, best_d = u, d
            if u == goal:
                status = 1
                break
        if expansions >= max_expansions:
            status = -1
            break
        expansions += 1
        for dr, dc in body_path_kernel.MOVES.tolist():
            vr, vc = ur + dr, uc + dc
            if not (0 <= vr < h and 0 <= vc < w):
                continue
            v = vr * w + vc
            if closed[v] or not math.isfinite(flat[v]) or abs(top[u] - top[v]) > max_dz:
                continue
            step = res
            if dr and dc:
                if not (math.isfinite(flat[ur * w + vc]) and math.isfinite(flat[vr * w + uc])):
                    continue
                step = res * math.sqrt(2.0)
            ng = g[u] + step * 0.5 * (flat[u] + flat[v])
            if ng < g[v]:
                g[v], parent[v] = ng, u
                hv = 0.0
                if goal >= 0:
                    ar, ac = abs(vr - gr), abs(vc - gc)
                    hv = (max(ar, ac) + (math.sqrt(2.0) - 1.0) * min(ar, ac)) * res * min_cost
                heapq.heappush(heap, (ng + hv, v))
    return status, g, parent, best, expansions


def segment_cost_reference(cost: np.ndarray, level: np.ndarray, max_dz: float, a: tuple[int, int],
                           b: tuple[int, int], res: float) -> float:
    """Cost of the straight line between two cell centres, sampled every half cell (inf across a blocked cell or
    a level change of more than ``max_dz`` between two samples)."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    m = max(1, math.ceil(2.0 * length))
    t = (np.arange(m) + 0.5) / m
    r = np.floor(a[0] + 0.5 + t * (b[0] - a[0])).astype(int)
    c = np.floor(a[1] + 0.5 + t * (b[1] - a[1])).astype(int)
    if not np.all(np.isfinite(cost[r, c])):
        return math.inf
    last = level[a]
    for v in level[r, c]:  # each sample against the last known level before it
        if abs(v - last) > max_dz:
            return math.inf
        if math.isfinite(v):
            last = v
    return float(np.sum(cost[r, c]) * (length * res / m))


def shortcut_reference(cost: np.ndarray, level: np.ndarray, max_dz: float, rows: np.ndarray, cols: np.ndarray,
                       g: np.ndarray, res: float, max_skip: int) -> np.ndarray:
    """``body_path_kernel.shortcut`` in numpy."""
    keep, i, n = [0], 0, len(rows)
    while i < n - 1:
        j = i + 1
        for k in range(i + 2, min(n, i + max_skip + 1)):
            if segment_cost_reference(cost, level, max_dz, (rows[i], cols[i]), (rows[k], cols[k]), res) > \
                    g[k] - g[i] + 1e-9:
                break
            j = k
        keep.append(j)
        i = j
    return np.array(keep, np.int64)
