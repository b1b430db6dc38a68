"""Compiled (numba) voxel grid of the terrain pipeline: the points sorted by map cell, then by z within a cell,
and averaged per (cell, z slice) voxel in one pass, equal to the plain numpy statement in filter_reference.

Compiled on first use (cached on disk where the package directory is writable); ``pipeline.warm_up()`` compiles
it on a tiny map, so a service pays that at start, not on its first scan."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}
_SMALL_GROUP = 24  # cells with more points than this are sorted with np.argsort instead of insertion sort


@nb.njit(**_OPTS)
def _sort_group_by_z(x, y, z, wt, s, e):
    """Stably sort the gathered points s..e by z (insertion sort for the usual few, merge sort when crowded)."""
    if e - s > _SMALL_GROUP:
        o = np.argsort(z[s:e], kind="mergesort")
        for arr in (x, y, z, wt):
            seg = arr[s:e][o]
            arr[s:e] = seg
        return
    for a in range(s + 1, e):
        xv, yv, zv, wv = x[a], y[a], z[a], wt[a]
        b = a - 1
        while b >= s and z[b] > zv:
            x[b + 1], y[b + 1], z[b + 1], wt[b + 1] = x[b], y[b], z[b], wt[b]
            b -= 1
        x[b + 1], y[b + 1], z[b + 1], wt[b + 1] = xv, yv, zv, wv


_DIGIT = 11  # bits per pass of the radix sort by cell: 2048 buckets, two passes for a map of 4 million cells
_COUNTING_SPAN = 8  # cell ids ranging over at most this many times the points: a counting sort over them


@nb.njit(**_OPTS)
def _radix_sort(order, key, span):
    """`order` stably sorted by `key` (keys in 0..span), _DIGIT bits a pass (both arrays are overwritten)."""
    m = len(order)
    buckets = 1 << _DIGIT
    order2, key2 = np.empty(m, np.int64), np.empty(m, np.int64)
    shift = 0
    while shift == 0 or (span - 1) >> shift > 0:
        counts = np.zeros(buckets + 1, np.int64)
        for q in range(m):
            counts[((key[q] >> shift) & (buckets - 1)) + 1] += 1
        for d in range(buckets):
            counts[d + 1] += counts[d]
        for q in range(m):
            d = (key[q] >> shift) & (buckets - 1)
            r = counts[d]
            counts[d] = r + 1
            order2[r], key2[r] = order[q], key[q]
        order, order2, key, key2 = order2, order, key2, key
        shift += _DIGIT
    return order


@nb.njit(**_OPTS)
def _gather_by_cell(xyz, weights, has_weights, cell, m, kmin, kmax):
    """(x, y, z, weight, cell) of the m points with cell >= 0 stably sorted by cell into contiguous arrays (read
    in order after it): a counting sort over the occupied cell ids when they range over few more cells than
    there are points, else a least-significant-digit radix sort (small bucket counts however wide the ids range:
    a sparse scan on a large map, where counts over the whole range would cost more than the points do)."""
    n = len(cell)
    span = max(kmax - kmin + 1, 1)
    order = np.empty(m, np.int64)
    if span <= _COUNTING_SPAN * m:
        counts = np.zeros(span + 1, np.int64)
        for i in range(n):
            if cell[i] >= 0:
                counts[cell[i] - kmin + 1] += 1
        for k in range(span):
            counts[k + 1] += counts[k]
        for i in range(n):
            k = cell[i]
            if k >= 0:
                order[counts[k - kmin]] = i
                counts[k - kmin] += 1
    else:
        key = np.empty(m, np.int64)
        q = 0
        for i in range(n):
            if cell[i] >= 0:
                order[q], key[q] = i, cell[i] - kmin
                q += 1
        order = _radix_sort(order, key, span)
    gx, gy, gz, gw = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    gc = np.empty(m, np.int64)
    for q in range(m):
        p = order[q]
        gx[q], gy[q], gz[q], gc[q] = xyz[0, p], xyz[1, p], xyz[2, p], cell[p]
        gw[q] = weights[p] if has_weights else 1.0
    return gx, gy, gz, gw, gc


@nb.njit(**_OPTS)
def voxel_grid(xyz, weights, has_weights, ox, oy, inv_res, h, w, leaf_z):
    """Average points per (map cell x leaf_z slice) voxel: (centroids (3, M), weights (M,), cells (M,), outside),
    sorted by (cell, z); points outside the map are dropped and counted.
    Reference: services.terrain.filter_reference:voxel_grid"""
    n = xyz.shape[1]
    cell = np.empty(n, np.int64)
    outside = 0
    zmin = np.inf
    kmin, kmax = h * w, -1
    for i in range(n):
        c = math.floor((xyz[0, i] - ox) * inv_res)
        r = math.floor((xyz[1, i] - oy) * inv_res)
        if c < 0 or c >= w or r < 0 or r >= h:
            cell[i] = -1
            outside += 1
            continue
        k = r * w + c
        cell[i] = k
        kmin = min(kmin, k)
        kmax = max(kmax, k)
        if xyz[2, i] < zmin:
            zmin = xyz[2, i]
    m = n - outside
    gx, gy, gz, gw, gc = _gather_by_cell(xyz, weights, has_weights, cell, m, kmin, kmax)
    out = np.empty((3, m))
    ow = np.empty(m)
    oc = np.empty(m, np.int64)
    nv = 0
    inv_leaf = 1.0 / leaf_z
    s = 0
    while s < m:
        k = gc[s]
        e = s + 1
        while e < m and gc[e] == k:
            e += 1
        _sort_group_by_z(gx, gy, gz, gw, s, e)
        a = s
        while a < e:
            iz = math.floor((gz[a] - zmin) * inv_leaf)
            sx = sy = sz = sw = 0.0
            b = a
            while b < e:
                if math.floor((gz[b] - zmin) * inv_leaf) != iz:
                    break
                wp = gw[b]
                sx += gx[b] * wp
                sy += gy[b] * wp
                sz += gz[b] * wp
                sw += wp
                b += 1
            out[0, nv] = sx / sw
            out[1, nv] = sy / sw
            out[2, nv] = sz / sw
            ow[nv] = sw
            oc[nv] = k
            nv += 1
            a = b
        s = e
    return out[:, :nv].copy(), ow[:nv].copy(), oc[:nv].copy(), outside
