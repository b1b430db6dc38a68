"""The swept-sole swing clearance compiled (numba): the highest terrain under the swinging sole along its swing.
Shared by the in-search swing limit (``StepDynamicsPostProcess``, ``fused_expand._clear``) and the final swing
planner (``SweptSoleSwing``), so both judge a swing by one rule.

A swing is sampled at most ``ds`` apart (every point of the sole, both ends included): the centre moves on the
straight line between the footholds and the yaw turns evenly. At each sample between the ends the sole's box,
grown by ``ds / 2`` for the move to the next sample, is read on ``near`` (the map with unknown cells filled) at
points at most a cell apart; at the ends, where the foot stands (its placement already judged that column), the
sole inset by half a cell (the cells it covers, not the ones its edge touches): that is the rule. A foot standing a centimetre from a wall can lift off. ``bound``, the same map dilated by a disc, answers the same question with
``AXIS_POINTS`` reads per sample and never less, so the search reads the box only where the bound alone would
reject a step.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.numba_math import wrap_angle

#: points along the sole's long axis at which one sample reads the bound
AXIS_POINTS = 4


@njit(cache=True, nogil=True)
def _sample_count(x0, y0, yaw0, x1, y1, yaw1, ds, reach):
    """How many samples (both ends included) keep every point within ``reach`` of the sole's centre within ``ds``
    of where it was at the sample before."""
    move = math.hypot(x1 - x0, y1 - y0) + abs(wrap_angle(yaw1 - yaw0)) * reach
    return max(2, int(math.ceil(move / ds)) + 1)


@njit(cache=True, nogil=True)
def _read(grid, ox, oy, inv, px, py):
    hh, ww = grid.shape
    col = min(max(int(math.floor((px - ox) * inv)), 0), ww - 1)
    row = min(max(int(math.floor((py - oy) * inv)), 0), hh - 1)
    return grid[row, col]


@njit(cache=True, nogil=True)
def _box_top(near, ox, oy, res, px, py, yaw, length, width, grow):
    inv = 1.0 / res
    lu, lv = 0.5 * length + grow, 0.5 * width + grow
    nu, nv = int(math.ceil(2.0 * lu / res)) + 1, int(math.ceil(2.0 * lv / res)) + 1
    c, s = math.cos(yaw), math.sin(yaw)
    best = -np.inf
    for a in range(nu):
        u = -lu + 2.0 * lu * a / (nu - 1)
        for b in range(nv):
            v = -lv + 2.0 * lv * b / (nv - 1)
            h = _read(near, ox, oy, inv, px + c * u - s * v, py + s * u + c * v)
            if h > best:
                best = h
    return best


@njit(cache=True, nogil=True)
def _bound_top(bound, ox, oy, res, px, py, yaw, half):
    inv = 1.0 / res
    c, s = math.cos(yaw), math.sin(yaw)
    best = -np.inf
    for j in range(AXIS_POINTS):
        u = -half + 2.0 * half * j / (AXIS_POINTS - 1)
        h = _read(bound, ox, oy, inv, px + c * u, py + s * u)
        if h > best:
            best = h
    return best


@njit(cache=True, nogil=True)
def sole_tops(near, ox, oy, res, ds, length, width, x0, y0, yaw0, x1, y1, yaw1):
    """The highest terrain under the sole (``length`` x ``width``) at each sample of one swing from (x0, y0, yaw0)
    to (x1, y1, yaw1).

    Reference: services.planner.plugins.swing_clearance:sole_tops_reference"""
    reach = math.hypot(0.5 * length, 0.5 * width) + 0.5 * ds
    n = _sample_count(x0, y0, yaw0, x1, y1, yaw1, ds, reach)
    dyaw = wrap_angle(yaw1 - yaw0)
    out = np.empty(n)
    for k in range(n):
        t = k / (n - 1)
        out[k] = _box_top(near, ox, oy, res, x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, yaw0 + dyaw * t, length, width,
                          -0.5 * res if k == 0 or k == n - 1 else 0.5 * ds)
    return out


@njit(cache=True, nogil=True)
def swept_within(bound, near, ox, oy, res, ds, half, length, width, x0, y0, yaw0, x1, y1, yaw1, limit):
    """Whether the highest terrain under the sole over each swing from (x0, y0, yaw0) to (x1[i], y1[i], yaw1[i])
    stays at or below ``limit[i]``: the maximum of ``sole_tops`` per candidate, read on ``bound`` (one read per
    axis point) and on ``near`` only at samples whose bound is above the limit.

    Reference: services.planner.plugins.swing_clearance:swept_within_reference"""
    m = len(x1)
    out = np.ones(m, np.bool_)
    reach = math.hypot(0.5 * length, 0.5 * width) + 0.5 * ds
    for i in range(m):
        n = _sample_count(x0, y0, yaw0, x1[i], y1[i], yaw1[i], ds, reach)
        dyaw = wrap_angle(yaw1[i] - yaw0)
        lim = limit[i]
        for k in range(n):
            t = k / (n - 1)
            px, py, yaw = x0 + (x1[i] - x0) * t, y0 + (y1[i] - y0) * t, yaw0 + dyaw * t
            if _bound_top(bound, ox, oy, res, px, py, yaw, half) <= lim:
                continue
            if _box_top(near, ox, oy, res, px, py, yaw, length, width,
                        -0.5 * res if k == 0 or k == n - 1 else 0.5 * ds) > lim:
                out[i] = False
                break
    return out


@njit(cache=True, nogil=True)
def swept_bound(bound, ox, oy, res, ds, half, length, width, x0, y0, yaw0, x1, y1, yaw1):
    """A bound, never below ``sole_tops``' maximum, on the highest terrain under the sole over each swing from
    (x0, y0, yaw0) to (x1[i], y1[i], yaw1[i]): the swing height the search reports for a step it keeps.

    Reference: services.planner.plugins.swing_clearance:swept_bound_reference"""
    m = len(x1)
    out = np.empty(m)
    reach = math.hypot(0.5 * length, 0.5 * width) + 0.5 * ds
    for i in range(m):
        n = _sample_count(x0, y0, yaw0, x1[i], y1[i], yaw1[i], ds, reach)
        dyaw = wrap_angle(yaw1[i] - yaw0)
        best = -np.inf
        for k in range(n):
            t = k / (n - 1)
            h = _bound_top(bound, ox, oy, res, x0 + (x1[i] - x0) * t, y0 + (y1[i] - y0) * t, yaw0 + dyaw * t, half)
            if h > best:
                best = h
        out[i] = best
    return out
