"""``ElevationTerrainModel.place`` compiled: align, fill centre holes, settle and refine in one call.

The search asks for a few soles at a time, thousands of times per plan; the numpy form spends most of each
call on its own overhead. This follows it step for step (``place_reference``; tests compare the two).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from common.terrain.align_kernel import align_soles, known_cell


@njit(cache=True, nogil=True)
def _align_one(buf, x, y, yaw, uv, clearance, max_intrusion, lift):
    """(z, roll, pitch, support, unknown, intrusion, valid) of one sole ``lift`` above the centre height.

    Reference: services.planner.plugins.terrain_model:ElevationTerrainModel._align"""
    hf, nf, inv, offx, offy, w, h, stride = buf
    z, roll, pitch, _, sup, intr, unk, valid = align_soles(
        hf, nf, inv, offx, offy, w, h, stride, np.array([x]), np.array([y]), np.array([yaw]), uv, clearance - lift,
        max_intrusion + lift)
    support = min(max(sup[0], 0.0), 1.0) if valid[0] else 0.0
    intrusion = intr[0] if math.isfinite(intr[0]) else 0.0
    return z[0], roll[0], pitch[0], support, unk[0], intrusion, valid[0]


@njit(cache=True, nogil=True)
def place_soles(buf, x, y, yaw, uv, uv_refine, refine, clearance, max_intrusion, max_settle, settle_step,
                refine_lo, refine_hi, holes, rim):
    """(z, roll, pitch, support, unknown, intrusion, valid) of soles at (x, y, yaw); ``holes`` (K, 2): the offsets
    tried, nearest first, for a sole whose centre cell has no height; ``rim`` (R, 2): points round the sole's
    outline whose terrain counts in the intrusion (none: only the contact samples do).

    Reference: services.planner.plugins.terrain_model:ElevationTerrainModel.place_reference"""
    n = x.size
    out = np.empty((6, n))
    valid = np.empty(n, np.bool_)
    for i in range(n):
        px, py = x[i], y[i]
        z, roll, pitch, sup, unk, intr, ok = _align_one(buf, px, py, yaw[i], uv, clearance, max_intrusion, 0.0)
        if not ok:
            for j in range(holes.shape[0]):
                if known_cell(buf, px + holes[j, 0], py + holes[j, 1]):
                    px, py = px + holes[j, 0], py + holes[j, 1]
                    z, roll, pitch, sup, unk, intr, ok = _align_one(buf, px, py, yaw[i], uv, clearance,
                                                                    max_intrusion, 0.0)
                    break
        edge = -np.inf
        if ok and rim.shape[0]:
            edge = _align_one(buf, px, py, yaw[i], rim, clearance, max_intrusion, 0.0)[5]
            intr = max(intr, edge)
        lift = 0.0
        if ok and intr > max_intrusion and intr <= max_settle + max_intrusion:
            lift = math.ceil((intr - max_intrusion) / settle_step - 1e-9) * settle_step
            _, _, _, sup, unk, again, _ = _align_one(buf, px, py, yaw[i], uv, clearance, max_intrusion, lift)
            intr = max(again, edge) - lift
        if refine and ok and sup > refine_lo and sup < refine_hi:
            _, _, _, sup, unk, again, _ = _align_one(buf, px, py, yaw[i], uv_refine, clearance, max_intrusion, lift)
            intr = max(again, edge) - lift
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i], out[5, i] = z + lift, roll, pitch, sup, unk, intr
        valid[i] = ok
    return out, valid
