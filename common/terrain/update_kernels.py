"""Compiled (numba) gather and scatter of the changed cells of a compact terrain update (update_codec)."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True}
UNKNOWN_Q = -32768
NORMAL_SCALE = 32767.0


@nb.njit(**_OPTS)
def _span(tile, ts, n):
    """How many of a tile's ``ts`` rows (or columns) lie within a map ``n`` cells long: the last tile's are cut."""
    return max(0, min(ts, n - tile * ts))


@nb.njit(**_OPTS)
def _sent(r, c, since, only_known, height, cell_version):
    """Whether cell (r, c) goes in the update: changed after version ``since`` (and known, with ``only_known``)."""
    return cell_version[r, c] > since and (not only_known or math.isfinite(height[r, c]))


@nb.njit(**_OPTS)
def gather(tr, tc, ts, since, only_known, height, normal, variance, stamp, cell_version, step):
    """The changed cells of tiles (tr, tc) in update order: (counts, mask bytes, base, q, qn, sigma, stamps,
    wide): `wide` flags the tiles whose heights span more than int16 steps (the caller coarsens their step).

    Reference: common.terrain.update_codec:gather_reference"""
    h, w = height.shape
    nt = tr.size
    nbytes = (ts * ts + 7) // 8
    counts = np.zeros(nt, np.int64)
    for t in range(nt):
        for i in range(_span(tr[t], ts, h)):
            r = tr[t] * ts + i
            for j in range(_span(tc[t], ts, w)):
                if _sent(r, tc[t] * ts + j, since, only_known, height, cell_version):
                    counts[t] += 1
    n = counts.sum()
    mask = np.zeros((nt, nbytes), np.uint8)
    base = np.zeros(nt, np.int64)
    q = np.empty(n, np.int16)
    qn = np.empty((n, 2), np.int16)
    sigma = np.empty(n, np.float32)
    stamps = np.empty(n)
    wide = np.zeros(nt, np.bool_)
    steps = np.empty(n, np.int64)  # each cell's height in steps of its tile (before the tile base is known)
    known = np.empty(n, np.bool_)
    at = 0
    for t in range(nt):
        lo, hi = np.iinfo(np.int64).max, np.iinfo(np.int64).min
        start = at
        for i in range(_span(tr[t], ts, h)):
            r = tr[t] * ts + i
            for j in range(_span(tc[t], ts, w)):
                c = tc[t] * ts + j
                if not _sent(r, c, since, only_known, height, cell_version):
                    continue
                hv = height[r, c]
                k = i * ts + j
                mask[t, k >> 3] |= np.uint8(128 >> (k & 7))
                known[at] = math.isfinite(hv)
                if known[at]:
                    v = np.int64(round(hv / step[t]))
                    steps[at] = v
                    lo, hi = min(lo, v), max(hi, v)
                nx, ny = normal[r, c, 0], normal[r, c, 1]
                if math.isfinite(nx) and math.isfinite(ny):
                    qn[at, 0] = np.int16(max(-32767.0, min(32767.0, round(nx * NORMAL_SCALE))))
                    qn[at, 1] = np.int16(max(-32767.0, min(32767.0, round(ny * NORMAL_SCALE))))
                else:
                    qn[at, 0] = qn[at, 1] = UNKNOWN_Q
                var = variance[r, c]
                sigma[at] = math.sqrt(var) if var >= 0 else np.nan
                stamps[at] = stamp[r, c]
                at += 1
        if lo > hi:
            lo = hi = 0
        if hi - lo > 65534:
            wide[t] = True
        b = (lo + hi) // 2
        base[t] = b
        for a in range(start, at):
            q[a] = np.int16(max(-32767, min(32767, steps[a] - b))) if known[a] else UNKNOWN_Q
    return counts, mask, base, q, qn, sigma, stamps, wide


@nb.njit(**_OPTS)
def cells(mask, tr, tc, ts, h, w, counts):
    """(rows, cols) of the set mask bits, tile after tile; empty arrays when a count disagrees or a cell falls
    outside the map.

    Reference: common.terrain.update_codec:cells_reference"""
    nt = tr.size
    n = counts.sum()
    rows = np.empty(n, np.int64)
    cols = np.empty(n, np.int64)
    at = 0
    bad = (np.full(0, -1, np.int64), np.full(0, -1, np.int64))
    for t in range(nt):
        k0 = at
        for k in range(ts * ts):
            if mask[t, k >> 3] & (128 >> (k & 7)):
                if at >= n:
                    return bad
                r, c = tr[t] * ts + k // ts, tc[t] * ts + k % ts
                if r >= h or c >= w:
                    return bad
                rows[at], cols[at] = r, c
                at += 1
        if at - k0 != counts[t]:
            return bad
    return rows, cols
