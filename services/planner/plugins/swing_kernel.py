"""The swept-sole swing clearance compiled (numba): the highest terrain under the swinging sole along its swing.
Shared by the in-search swing limit (``StepDynamicsPostProcess``, ``fused_expand._clear``) and the final swing
planner (``SweptSoleSwing``), so both judge a swing by one rule."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.numba_math import wrap_angle

#: points along the sole's long axis at which one swing sample reads the dilated grid
AXIS_POINTS = 4


@njit(cache=True, nogil=True)
def sample_count(x0, y0, yaw0, x1, y1, yaw1, ds, half):
    """How many samples (both ends included) keep every axis point of the sole within ``ds`` of the last."""
    move = math.hypot(x1 - x0, y1 - y0) + abs(wrap_angle(yaw1 - yaw0)) * half
    return max(2, int(math.ceil(move / ds)) + 1)


@njit(cache=True, nogil=True)
def _top_at(grid, ox, oy, inv, px, py, yaw, half):
    hh, ww = grid.shape
    c, s = math.cos(yaw), math.sin(yaw)
    best = -np.inf
    for j in range(AXIS_POINTS):
        u = -half + 2.0 * half * j / (AXIS_POINTS - 1)
        col = min(max(int(math.floor((px + c * u - ox) * inv)), 0), ww - 1)
        row = min(max(int(math.floor((py + s * u - oy) * inv)), 0), hh - 1)
        v = grid[row, col]
        if v > best:
            best = v
    return best


@njit(cache=True, nogil=True)
def sole_tops(grid, ox, oy, res, ds, half, x0, y0, yaw0, x1, y1, yaw1):
    """The highest terrain under the sole at each sample of one swing from (x0, y0, yaw0) to (x1, y1, yaw1): the
    centre moves on the straight line and the yaw turns evenly, samples at most ``ds`` apart, both ends included.
    ``grid`` is the map dilated by the sole's half-width (``swing_clearance.clearance_grid``), read at
    ``AXIS_POINTS`` points of the sole's long axis within ``half`` of the centre.

    Reference: services.planner.plugins.swing_clearance:sole_tops_reference"""
    n = sample_count(x0, y0, yaw0, x1, y1, yaw1, ds, half)
    dyaw = wrap_angle(yaw1 - yaw0)
    inv = 1.0 / res
    out = np.empty(n)
    for k in range(n):
        t = k / (n - 1)
        out[k] = _top_at(grid, ox, oy, inv, x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, yaw0 + dyaw * t, half)
    return out


@njit(cache=True, nogil=True)
def swept_top(grid, ox, oy, res, ds, half, x0, y0, yaw0, x1, y1, yaw1):
    """The highest terrain under the sole over each whole swing from (x0, y0, yaw0) to (x1[i], y1[i], yaw1[i]):
    the maximum of ``sole_tops`` per candidate, without its arrays.

    Reference: services.planner.plugins.swing_clearance:swept_top_reference"""
    m = len(x1)
    out = np.empty(m)
    inv = 1.0 / res
    for i in range(m):
        n = sample_count(x0, y0, yaw0, x1[i], y1[i], yaw1[i], ds, half)
        dyaw = wrap_angle(yaw1[i] - yaw0)
        best = -np.inf
        for k in range(n):
            t = k / (n - 1)
            v = _top_at(grid, ox, oy, inv, x0 + (x1[i] - x0) * t, y0 + (y1[i] - y0) * t, yaw0 + dyaw * t, half)
            if v > best:
                best = v
        out[i] = best
    return out
