"""Compiled (numba) top-surface fusion: points sorted by (cell, z) into the map layers, in one pass.

It is compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles it on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}


@nb.njit(**_OPTS)
def fuse_cells(cells, z, wts, height, variance, stamp, misses, pending, cell_version, tile_versions, tile_size,
               version, stamp_now, band, sensor_var, gate_sigma, gate_abs, min_variance, clear_after, min_weight,
               trigger, confirm_weight, confirm_new):
    """Top-surface fusion of points sorted by (cell, z) into the map layers, in place.

    Per cell: the weighted mean of the points within `band` of the cell's top point; a higher surface replaces
    the cell (at once when it rests on at least `confirm_weight` points, or `confirm_new` for a cell not
    known yet, else when the next scan confirms it, so a stray return invents nothing), a consistent one is averaged by inverse variance, a lower one only
    after `clear_after` consecutive contradicting scans. Returns the flat ids of the cells written (stamped with `version`) and of
    those among them whose height moved by more than `trigger` (or became known).

    Reference: services.terrain.fusion_reference:fuse_cells"""
    n = len(cells)
    w = height.shape[1]
    changed = np.empty(n, np.int64)
    moved = np.empty(n, np.int64)
    nc = nm = 0
    s = 0
    while s < n:
        k = cells[s]
        e = s + 1
        while e < n and cells[e] == k:
            e += 1
        top = z[e - 1]
        sw = swz = swzz = 0.0
        for i in range(s, e):
            if z[i] >= top - band:
                sw += wts[i]
                swz += wts[i] * z[i]
                swzz += wts[i] * z[i] * z[i]
        s = e
        if sw < min_weight:
            continue
        r = k // w
        c = k - r * w
        zm = swz / sw
        spread = max(swzz / sw - zm * zm, 0.0)
        vm = (sensor_var + spread) / sw + min_variance
        h0 = np.float64(height[r, c])
        v0 = np.float64(variance[r, c])
        unknown = not math.isfinite(h0)
        if unknown or not math.isfinite(v0):
            v0 = 1.0
        gate = gate_sigma * math.sqrt(v0 + vm) + gate_abs
        higher = unknown or zm > h0 + gate
        lower = (not unknown) and zm < h0 - gate
        if higher:
            pz = pending[r, c]
            weak = sw < (confirm_new if unknown else confirm_weight)
            if weak and not (math.isfinite(pz) and abs(zm - pz) <= gate):
                pending[r, c] = zm
                continue
            new_h, new_v = zm, vm
            misses[r, c] = 0
        elif lower:
            mc = misses[r, c] + 1
            if mc >= clear_after:
                new_h, new_v = zm, vm
                misses[r, c] = 0
            else:
                misses[r, c] = min(mc, 255)
                continue
        else:
            fv = 1.0 / (1.0 / v0 + 1.0 / vm)
            new_h = (h0 / v0 + zm / vm) * fv
            new_v = fv
            misses[r, c] = 0
        pending[r, c] = np.nan
        height[r, c] = new_h
        variance[r, c] = max(new_v, min_variance)
        stamp[r, c] = stamp_now
        cell_version[r, c] = version
        tile_versions[r // tile_size, c // tile_size] = version
        changed[nc] = k
        nc += 1
        if unknown or abs(new_h - h0) > trigger:
            moved[nm] = k
            nm += 1
    return changed[:nc], moved[:nm]
