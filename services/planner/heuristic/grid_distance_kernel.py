"""Compiled (numba) shortest distances over the coarse cell grids of the two terrain-aware cost-to-go pieces.

Each request runs these from its goal feet, so they are per-request work: building a scipy graph and running its
Dijkstra cost 10-50 ms a request, walking the grid's neighbour offsets in place costs well under one. A correct
label-setting search yields the same distances whatever its heap (every label is the least ``d(u) + w`` over its
neighbours), so ``band_distances`` and ``guide_distances`` equal the scipy searches they replace, to the bit. The
guide's predecessors (which of several equally short ways in) may differ from scipy's where two ways in are equally
short to the bit and their cells equally far: each is the first one settled, and the heaps order such ties
differently; ``carrot_ahead`` walks them.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _sift_up(heap, pos, dist, i):
    """Move the heap entry at ``i`` up to where its distance belongs (``pos``: each node's heap index)."""
    node = heap[i]
    d = dist[node]
    while i > 0:
        parent = (i - 1) >> 1
        up = heap[parent]
        if dist[up] <= d:
            break
        heap[i] = up
        pos[up] = i
        i = parent
    heap[i] = node
    pos[node] = i


@njit(cache=True, nogil=True, inline="always")
def _lower(heap, pos, dist, size, node, d):
    """Set ``node``'s distance to ``d`` (below its current one), inserting it or moving it up; returns the size."""
    dist[node] = d
    i = pos[node]
    if i < 0:
        i = size
        size += 1
    heap[i] = node
    _sift_up(heap, pos, dist, i)
    return size


@njit(cache=True, nogil=True, inline="always")
def _pop(heap, pos, dist, size):
    """Remove the node of least distance; returns (node, new size)."""
    top = heap[0]
    pos[top] = -2  # settled
    size -= 1
    if size > 0:
        last = heap[size]
        d = dist[last]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and dist[heap[child + 1]] < dist[heap[child]]:
                child += 1
            if dist[heap[child]] >= d:
                break
            heap[i] = heap[child]
            pos[heap[i]] = i
            i = child
        heap[i] = last
        pos[last] = i
    return top, size


@njit(cache=True, nogil=True)
def band_distances(ok, lo, hi, offsets, lengths, max_rise, sources):
    """(rows * columns,) least distance from any of ``sources`` (flat cell indices) over cells linked at each of
    ``offsets`` ((K, 2) rows, columns: half of them, the graph is undirected) with length ``lengths[k]``, where
    both cells are ``ok`` and their height bands [``lo``, ``hi``] are at most ``max_rise`` apart (inf: no way).

    Reference: services.planner.plugins.informed_heuristic:InformedHeuristic._dijkstra_reference"""
    h, w = ok.shape
    n = h * w
    dist = np.full(n, np.inf)
    heap = np.empty(n, np.int64)
    pos = np.full(n, -1, np.int64)
    size = 0
    for s in sources:
        if pos[s] == -1:
            size = _lower(heap, pos, dist, size, s, 0.0)
    k2 = offsets.shape[0]
    dr = np.concatenate((offsets[:, 0], -offsets[:, 0]))
    dc = np.concatenate((offsets[:, 1], -offsets[:, 1]))
    step = np.concatenate((lengths, lengths))
    okf, lof, hif = ok.ravel(), lo.ravel(), hi.ravel()
    while size > 0:
        u, size = _pop(heap, pos, dist, size)
        d = dist[u]
        r, c = u // w, u % w
        lo_u, hi_u = lof[u], hif[u]
        for j in range(2 * k2):
            r2, c2 = r + dr[j], c + dc[j]
            if r2 < 0 or r2 >= h or c2 < 0 or c2 >= w:
                continue
            v = r2 * w + c2
            if pos[v] == -2 or not okf[v]:
                continue
            nd = d + step[j]
            if nd < dist[v] and max(lof[v] - hi_u, lo_u - hif[v]) <= max_rise:
                size = _lower(heap, pos, dist, size, v, nd)
    return dist


@njit(cache=True, nogil=True)
def _guide_links(heights, tall, ok, slow, offsets, base, mids, n_mid, max_dz, swing_clear):
    """(rows * columns, K) length of the link from each cell to the cell ``offsets[k]`` on (inf: none)."""
    h, w = ok.shape
    k2 = offsets.shape[0]
    out = np.full((h * w, k2), np.inf)
    for r in range(h):
        for c in range(w):
            if not ok[r, c]:
                continue
            for k in range(k2):
                r2, c2 = r + offsets[k, 0], c + offsets[k, 1]
                if r2 < 0 or r2 >= h or c2 < 0 or c2 >= w or not ok[r2, c2]:
                    continue
                if abs(heights[r, c] - heights[r2, c2]) > max_dz:
                    continue
                top = max(heights[r, c], heights[r2, c2]) + swing_clear
                clear = True
                for m in range(n_mid[k]):
                    if not tall[r + mids[k, m, 0], c + mids[k, m, 1]] <= top:
                        clear = False
                        break
                if clear:
                    out[r * w + c, k] = base[k] * (slow[r, c] + slow[r2, c2])
    return out


@njit(cache=True, nogil=True, inline="always")
def _relax(heap, pos, dist, pred, size, u, v, nd):
    """Lower ``v``'s distance to ``nd`` through ``u`` when that is shorter and ``v`` is not settled; the heap's size."""
    if nd < dist[v] and pos[v] != -2:
        size = _lower(heap, pos, dist, size, v, nd)
        pred[v] = u
    return size


@njit(cache=True, nogil=True)
def guide_distances(heights, tall, ok, slow, offsets, base, mids, n_mid, max_dz, swing_clear, sources):
    """(len(sources), rows * columns) least distance from each flat cell of ``sources`` and each cell's
    predecessor on its shortest path (-9999: none, as scipy's), over cells linked at each of ``offsets`` ((K, 2)
    rows, columns: half of them, the graph is undirected) where both cells are ``ok``, their ``heights`` differ
    by at most ``max_dz`` and each cell the link passes over (``mids[k, :n_mid[k]]``, offsets from the link's
    first cell) is no higher in ``tall`` than ``swing_clear`` above the higher end; a link at offset k is
    ``base[k] * (slow[a] + slow[b])`` long.

    Reference: services.planner.heuristic.guide_graph:distances_reference"""
    h, w = ok.shape
    n = h * w
    links = _guide_links(heights, tall, ok, slow, offsets, base, mids, n_mid, max_dz, swing_clear)
    k2 = offsets.shape[0]
    dist = np.full((len(sources), n), np.inf)
    pred = np.full((len(sources), n), -9999, np.int64)
    heap = np.empty(n, np.int64)
    for i in range(len(sources)):
        di, pi = dist[i], pred[i]
        pos = np.full(n, -1, np.int64)
        size = _lower(heap, pos, di, 0, sources[i], 0.0)
        while size > 0:
            u, size = _pop(heap, pos, di, size)
            d = di[u]
            r, c = u // w, u % w
            for k in range(k2):
                dr, dc = offsets[k, 0], offsets[k, 1]
                r2, c2 = r + dr, c + dc
                if 0 <= r2 < h and 0 <= c2 < w:
                    v = r2 * w + c2
                    size = _relax(heap, pos, di, pi, size, u, v, d + links[u, k])
                r2, c2 = r - dr, c - dc
                if 0 <= r2 < h and 0 <= c2 < w:
                    v = r2 * w + c2
                    size = _relax(heap, pos, di, pi, size, u, v, d + links[v, k])
    return dist, pred


@njit(cache=True, nogil=True)
def carrot_ahead(dist, pred, lookahead, ahead):
    """Per node, the node ``lookahead`` metres further along its shortest path (``pred``), walked on from
    ``ahead`` (at most 64 links); updates and returns ``ahead``.

    Reference: services.planner.heuristic.guide:_carrot_ahead_reference"""
    for i in range(dist.size):
        fi = dist[i] if np.isfinite(dist[i]) else -np.inf
        a = ahead[i]
        for _ in range(64):
            nxt = pred[a]
            fa = dist[a] if np.isfinite(dist[a]) else -np.inf
            if nxt < 0 or not (fi - fa < lookahead):
                break
            a = nxt
        ahead[i] = a
    return ahead
