"""``StepDynamicsPostProcess``'s swing clearance compiled (numba): the highest terrain under each swing segment.
Shared by the Python search (through the plugin) and the compiled search (``fused_expand._clear``)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def band_max(grid, ox, oy, res, step, x0, y0, x1, y1):
    """Highest value of ``grid`` sampled along each segment (x0, y0) -> (x1[i], y1[i]), at most ``step`` apart
    (the swing clearance; each segment sampled on its own, so a candidate's answer does not depend on the
    others in its batch).

    Reference: services.planner.plugins.post_process:StepDynamicsPostProcess._band_max_reference"""
    m = len(x1)
    out = np.empty(m)
    hh, ww = grid.shape
    inv = 1.0 / res
    for i in range(m):
        n = int(math.ceil(math.hypot(x1[i] - x0, y1[i] - y0) / step)) + 2
        best = -np.inf
        for k in range(n):
            t = k / (n - 1)
            px = x0 + (x1[i] - x0) * t
            py = y0 + (y1[i] - y0) * t
            c = min(max(int((px - ox) * inv), 0), ww - 1)
            r = min(max(int((py - oy) * inv), 0), hh - 1)
            v = grid[r, c]
            if v > best:
                best = v
        out[i] = best
    return out
