"""Plain numpy specification of the compiled top-surface fusion in fusion_kernels, which a test holds it equal to."""
from __future__ import annotations

import numpy as np


def fuse_cells(cells: np.ndarray, z: np.ndarray, wts: np.ndarray, height: np.ndarray, variance: np.ndarray,
               stamp: np.ndarray, misses: np.ndarray, pending: np.ndarray, cell_version: np.ndarray,
               tile_versions: np.ndarray, tile_size: int, version: int, stamp_now: float, band: float,
               sensor_var: float, gate_sigma: float, gate_abs: float, min_variance: float, clear_after: int,
               min_weight: float, trigger: float, confirm_weight: float,
               confirm_new: float) -> tuple[np.ndarray, np.ndarray]:
    """fusion_kernels.fuse_cells, all cells at once: each cell's weighted mean of its top band is gated against
    the map (higher replaces, once confirmed; lower replaces after `clear_after` scans; else inverse-variance
    mean), written in place; returns (cells written, those that moved by more than `trigger` or became known)."""
    if len(cells) == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    start = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
    end = np.r_[start[1:], len(cells)]
    in_band = np.where(z >= np.repeat(z[end - 1], end - start) - band, wts, 0.0)
    sw, swz, swzz = (np.add.reduceat(v, start) for v in (in_band, in_band * z, in_band * z * z))
    ok = sw >= min_weight
    k, sw, swz, swzz = cells[start][ok], sw[ok], swz[ok], swzz[ok]
    r, c = k // height.shape[1], k % height.shape[1]
    zm = swz / sw
    vm = (sensor_var + np.maximum(swzz / sw - zm * zm, 0.0)) / sw + min_variance
    h0, v0 = height[r, c].astype(np.float64), variance[r, c].astype(np.float64)
    unknown = ~np.isfinite(h0)
    v0 = np.where(unknown | ~np.isfinite(v0), 1.0, v0)
    gate = gate_sigma * np.sqrt(v0 + vm) + gate_abs
    higher = unknown | (zm > h0 + gate)
    lower = ~unknown & (zm < h0 - gate)
    pz = pending[r, c]
    weak = sw < np.where(unknown, confirm_new, confirm_weight)
    waits = higher & weak & ~(np.isfinite(pz) & (np.abs(zm - pz) <= gate))
    pending[r[waits], c[waits]] = zm[waits]
    count = misses[r, c].astype(np.int64) + 1
    holds = lower & (count < clear_after)
    misses[r[holds], c[holds]] = np.minimum(count[holds], 255)
    write = ~waits & ~holds
    fv = 1.0 / (1.0 / v0 + 1.0 / vm)
    replace = higher | lower
    new_h = np.where(replace, zm, (h0 / v0 + zm / vm) * fv)[write]
    new_v = np.where(replace, vm, fv)[write]
    r, c, k = r[write], c[write], k[write]
    misses[r, c] = 0
    pending[r, c] = np.nan
    height[r, c] = new_h
    variance[r, c] = np.maximum(new_v, min_variance)
    stamp[r, c] = stamp_now
    cell_version[r, c] = version
    tile_versions[r // tile_size, c // tile_size] = version
    moved = unknown[write] | (np.abs(new_h - h0[write]) > trigger)
    return k, k[moved]
