"""Compiled (numba) lattice snapping: the candidate poses of an expansion to unique lattice cells in one pass."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.numba_math import wrap_angle

TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def snap_unique(x, y, yaw, cell, bin_size, bins, ix0, iy0, width, height):
    """(cell keys ascending, x, y, yaw) of the distinct lattice cells (cell, yaw bin) that poses snap to inside
    the region, in one pass.

    Reference: services.planner.core.state:Lattice.snap_unique_reference"""
    n = x.size
    keys = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        ix = np.int64(np.rint(x[i] / cell)) - ix0
        iy = np.int64(np.rint(y[i] / cell)) - iy0
        if ix < 0 or ix >= width or iy < 0 or iy >= height:
            continue
        ib = np.int64(np.rint(yaw[i] / bin_size)) % bins
        keys[m] = (iy * width + ix) * bins + ib
        m += 1
    ck = np.unique(keys[:m])
    k = ck.size
    xs, ys, yaws = np.empty(k), np.empty(k), np.empty(k)
    for j in range(k):
        rest, ib = divmod(ck[j], bins)
        iy, ix = divmod(rest, width)
        xs[j] = (ix + ix0) * cell
        ys[j] = (iy + iy0) * cell
        yaws[j] = wrap_angle(ib * bin_size)
    return ck, xs, ys, yaws
