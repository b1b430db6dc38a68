"""The body path's search over traversability cells, compiled: A* (Dijkstra without a goal) and the shortcut
that straightens its cell path. ``body_search.py`` holds the same two in plain Python, the reference."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: the eight moves: row offset, column offset
MOVES = np.array([[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], np.int64)


@njit(cache=True)
def _less(fa, na, fb, nb):
    return fa < fb or (fa == fb and na < nb)


@njit(cache=True)
def _push(hf, hn, size, f, n):
    i = size
    hf[i], hn[i] = f, n
    while i > 0:
        p = (i - 1) // 2
        if not _less(hf[i], hn[i], hf[p], hn[p]):
            break
        hf[i], hf[p] = hf[p], hf[i]
        hn[i], hn[p] = hn[p], hn[i]
        i = p
    return size + 1


@njit(cache=True)
def _pop(hf, hn, size):
    f, n = hf[0], hn[0]
    size -= 1
    hf[0], hn[0] = hf[size], hn[size]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < size and _less(hf[a], hn[a], hf[m], hn[m]):
            m = a
        if b < size and _less(hf[b], hn[b], hf[m], hn[m]):
            m = b
        if m == i:
            break
        hf[i], hf[m] = hf[m], hf[i]
        hn[i], hn[m] = hn[m], hn[i]
        i = m
    return f, n, size


@njit(cache=True)
def astar(cost, level, max_dz, start, goal, res, min_cost, max_expansions):
    """A* from cell ``start`` to cell ``goal`` (row * columns + column; -1: none, explore everything) over
    ``cost`` (per metre, inf: blocked), 8-connected, a diagonal only between two free orthogonal cells, no edge
    between two cells whose ``level`` (NaN: unknown) differs by more than ``max_dz``, an edge costing its length
    times the mean of its two cells' costs, ordered by g + octile distance * ``min_cost``.
    Returns (status: 1 found, 0 the open list emptied, -1 ``max_expansions`` reached; g per cell (inf: not
    reached); parent per cell (-1: none); the expanded cell nearest the goal; expansions).

    Reference: services.planner.heuristic.body_search:astar_reference"""
    h, w = cost.shape
    n = h * w
    flat = cost.ravel()
    top = level.ravel()
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    cap = 8 * n + 1
    hf = np.empty(cap)
    hn = np.empty(cap, np.int64)
    gr, gc = (goal // w, goal % w) if goal >= 0 else (0, 0)
    g[start] = 0.0
    size = _push(hf, hn, 0, 0.0, start)
    best, best_d = start, np.inf
    expansions = 0
    status = 0
    while size > 0:
        _f, u, size = _pop(hf, hn, size)
        if closed[u]:
            continue
        closed[u] = True
        ur, uc = u // w, u % w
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
        for k in range(8):
            dr, dc = MOVES[k, 0], MOVES[k, 1]
            vr, vc = ur + dr, uc + dc
            if vr < 0 or vr >= h or vc < 0 or vc >= w:
                continue
            v = vr * w + vc
            if closed[v] or not math.isfinite(flat[v]) or abs(top[u] - top[v]) > max_dz:
                continue
            step = res
            if dr != 0 and dc != 0:
                if not (math.isfinite(flat[ur * w + vc]) and math.isfinite(flat[vr * w + uc])):
                    continue
                step = res * math.sqrt(2.0)
            ng = g[u] + step * 0.5 * (flat[u] + flat[v])
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                hv = 0.0
                if goal >= 0:
                    ar, ac = abs(vr - gr), abs(vc - gc)
                    hv = (max(ar, ac) + (math.sqrt(2.0) - 1.0) * min(ar, ac)) * res * min_cost
                size = _push(hf, hn, size, ng + hv, v)
    return status, g, parent, best, expansions


@njit(cache=True)
def _segment_cost(cost, level, max_dz, r0, c0, r1, c1, res):
    """Cost of the straight line between two cell centres, sampled every half cell (inf if it crosses a blocked
    cell or a level change of more than ``max_dz`` between two samples)."""
    length = math.hypot(r1 - r0, c1 - c0)
    m = max(1, int(math.ceil(2.0 * length)))
    ds = length * res / m
    total = 0.0
    last = level[r0, c0]
    for s in range(m):
        t = (s + 0.5) / m
        r = int(math.floor(r0 + 0.5 + t * (r1 - r0)))
        c = int(math.floor(c0 + 0.5 + t * (c1 - c0)))
        total += cost[r, c]
        if not math.isfinite(total) or abs(level[r, c] - last) > max_dz:
            return np.inf
        if math.isfinite(level[r, c]):
            last = level[r, c]
    return total * ds


@njit(cache=True)
def shortcut(cost, level, max_dz, rows, cols, g, res, max_skip):
    """Indices of the cell path (``rows``, ``cols``, costs so far ``g``) kept when each kept cell is joined to the
    farthest later one (at most ``max_skip`` on) that a straight line reaches at no more cost than the path, over
    no level change of more than ``max_dz``.

    Reference: services.planner.heuristic.body_search:shortcut_reference"""
    n = len(rows)
    keep = np.empty(n, np.int64)
    m = 0
    i = 0
    keep[m] = 0
    m += 1
    while i < n - 1:
        j = i + 1
        for k in range(i + 2, min(n, i + max_skip + 1)):
            if _segment_cost(cost, level, max_dz, rows[i], cols[i], rows[k], cols[k], res) > g[k] - g[i] + 1e-9:
                break
            j = k
        keep[m] = j
        m += 1
        i = j
    return keep[:m]


@njit(cache=True)
def block_stats(height, up, r_first, c_first, k, h, w, max_dz):
    """Per cell of an (h, w) grid of k x k map-cell blocks, cell (0, 0) starting at map cell (``r_first``,
    ``c_first``): how many map cells are known, their lowest and highest height, the share of them on its top (at
    most ``max_dz`` below the highest) and the top's mean |normal z| (NaN normals count as level). Blocks not
    wholly on the map stay unknown (0 known, top share 0, normal z 1).

    Reference: services.planner.heuristic.traversability:block_stats_reference"""
    H, W = height.shape
    n = np.zeros((h, w))
    lo = np.full((h, w), np.inf)
    hi = np.full((h, w), -np.inf)
    share = np.zeros((h, w))
    nz = np.ones((h, w))
    for i in range(h):
        r0 = r_first + i * k
        if r0 < 0 or r0 + k > H:
            continue
        for j in range(w):
            c0 = c_first + j * k
            if c0 < 0 or c0 + k > W:
                continue
            cnt, a, b = 0, np.inf, -np.inf
            for r in range(r0, r0 + k):
                for c in range(c0, c0 + k):
                    z = height[r, c]
                    if math.isfinite(z):
                        cnt += 1
                        a = min(a, z)
                        b = max(b, z)
            if cnt == 0:
                continue
            top, su = 0, 0.0
            for r in range(r0, r0 + k):
                for c in range(c0, c0 + k):
                    z = height[r, c]
                    if math.isfinite(z) and z >= b - max_dz:
                        top += 1
                        u = abs(up[r, c])
                        su += u if math.isfinite(u) else 1.0
            n[i, j], lo[i, j], hi[i, j] = cnt, a, b
            share[i, j], nz[i, j] = top / cnt, su / top
    return n, lo, hi, share, nz
