"""A state of the compiled search: its pose from its key (or the start's), and whether it stands at the goal."""
from __future__ import annotations

import math

from numba import njit

from services.planner.core.numba_math import wrap_angle
from services.planner.search.fused_layout import (
    I_BINS,
    I_H,
    I_IX0,
    I_IY0,
    I_START_KEY,
    I_STORE_DX,
    I_STORE_DY,
    I_STORE_W,
    I_W,
    P_BIN,
    P_CELL,
    P_TOL_XY,
    P_TOL_YAW,
)


@njit(cache=True, nogil=True)
def state_pose(key, fp, ip, start, values):
    """(leg, x, y, z, roll, pitch, yaw, support) of a state.

    Reference: services.planner.search.environment:FootstepEnvironment.pose"""
    if key == ip[I_START_KEY]:
        return start[0, 0], start[0, 1], start[0, 2], start[0, 3], start[0, 4], start[0, 5], start[0, 6], start[0, 7]
    if key < 0:
        return start[1, 0], start[1, 1], start[1, 2], start[1, 3], start[1, 4], start[1, 5], start[1, 6], start[1, 7]
    bins, w = ip[I_BINS], ip[I_W]
    cpl = bins * w * ip[I_H]
    leg = key // cpl
    ck = key - leg * cpl
    rest, ib = divmod(ck, bins)
    iy, ix = divmod(rest, w)
    wk = ((iy + ip[I_STORE_DY]) * ip[I_STORE_W] + ix + ip[I_STORE_DX]) * bins + ib
    yaw = wrap_angle(ib * fp[P_BIN])
    return (float(leg), (ix + ip[I_IX0]) * fp[P_CELL], (iy + ip[I_IY0]) * fp[P_CELL], float(values[wk, 0]),
            float(values[wk, 1]), float(values[wk, 2]), yaw, float(values[wk, 3]))


@njit(cache=True, nogil=True)
def at_goal(st, fp, goal):
    """Whether stance ``st`` is within the goal tolerance of its goal foot (the closing step is tried from it).

    Reference: services.planner.search.environment:FootstepEnvironment.at_goal"""
    sl = int(st[0])
    return (math.hypot(st[1] - goal[sl, 1], st[2] - goal[sl, 2]) <= fp[P_TOL_XY]
            and abs(wrap_angle(st[6] - goal[sl, 6])) <= fp[P_TOL_YAW])
