"""Compiled (numba) sole placement: ElevationMap.align_feet for N candidate soles in one pass.

The planner places every new candidate foot through it. Written out per sole it avoids the thirty-odd small
numpy temporaries the vectorised form needs per call, which dominate at the few dozen soles an expansion asks
for. The arithmetic follows the vectorised reference (``ElevationMap.align_feet_reference``) step by step.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True}


@nb.njit(inline="always", **_OPTS)
def _clip_index(f, limit):
    """A floor()ed grid coordinate as an index into the padded buffer's interior range [0, limit]: anything
    below zero or above limit lands on limit (the NaN border), as the unsigned clip of the reference does."""
    if f < 0.0 or f > limit:
        return limit
    return int(f)


@nb.njit(**_OPTS)
def known_cell(buf, x, y):
    """Whether the map cell containing (x, y) has a height, on the map's ``sole_buffers()``; off the map is
    unknown.

    Reference: common.terrain.terrain_map:ElevationMap.known_at"""
    hf, _, inv, offx, offy, w, h, stride = buf
    cell = (_clip_index(math.floor(y * inv + offy), h) * stride + _clip_index(math.floor(x * inv + offx), w)
            + stride + 1)
    return math.isfinite(hf[cell])


@nb.njit(**_OPTS)
def align_soles(hf, nf, inv, offx, offy, w, h, stride, x, y, yaw, uv, clearance, max_intrusion):
    """(z, roll, pitch, normal, support, max_intrusion, unknown_fraction, valid_center) of soles centred at
    (x, y) with heading yaw, on the NaN-bordered flat height/normal buffers hf (H+2)(W+2) and nf (.., 3).

    Reference: common.terrain.terrain_map:ElevationMap.align_feet_reference"""
    n = x.size
    count = uv.shape[0]
    inv_count = 1.0 / count
    z_out = np.empty(n)
    roll_out = np.empty(n)
    pitch_out = np.empty(n)
    normal_out = np.empty((n, 3))
    support = np.empty(n)
    intrusion = np.empty(n)
    unknown = np.empty(n)
    valid = np.empty(n, np.bool_)
    for k in range(n):
        gx = x[k] * inv + offx
        gy = y[k] * inv + offy
        cell = _clip_index(math.floor(gy), h) * stride + _clip_index(math.floor(gx), w) + stride + 1
        bx, by = gx + 0.5, gy + 0.5
        fx, fy = math.floor(bx), math.floor(by)
        tx, ty = bx - fx, by - fy
        ux, uy = 1.0 - tx, 1.0 - ty
        c0 = _clip_index(fy, h) * stride + _clip_index(fx, w)
        bil = ((np.float64(hf[c0]) * (ux * uy) + np.float64(hf[c0 + 1]) * (tx * uy))
               + np.float64(hf[c0 + stride]) * (ux * ty)) + np.float64(hf[c0 + stride + 1]) * (tx * ty)
        z = bil if math.isfinite(bil) else np.float64(hf[cell])
        n0, n1, n2 = np.float64(nf[cell, 0]), np.float64(nf[cell, 1]), np.float64(nf[cell, 2])
        normal_out[k, 0], normal_out[k, 1], normal_out[k, 2] = n0, n1, n2
        if not math.isfinite(n2):
            n0, n1, n2 = 0.0, 0.0, 1.0
        cy, sy = math.cos(yaw[k]), math.sin(yaw[k])
        lx = cy * n0 + sy * n1
        ly = cy * n1 - sy * n0
        cr = math.sqrt(lx * lx + n2 * n2)
        pitch_out[k] = math.atan2(lx, n2)
        roll_out[k] = math.atan2(-ly, cr)
        icr = 1.0 / cr
        a = n2 * icr
        q = lx * ly * icr
        ax0, ax1, ax2 = cy * a, sy * a, -lx * icr
        ay0, ay1, ay2 = -cy * q - sy * cr, -sy * q + cy * cr, -n2 * ly * icr
        contacts = 0
        nans = 0
        worst = -np.inf
        seen = False
        for s in range(count):
            u, v = uv[s, 0], uv[s, 1]
            px = u * ax0 + v * ay0 + x[k]
            py = u * ax1 + v * ay1 + y[k]
            pz = u * ax2 + v * ay2 + z
            sc = (_clip_index(math.floor(py * inv + offy), h) * stride
                  + _clip_index(math.floor(px * inv + offx), w) + stride + 1)
            d = np.float64(hf[sc]) - pz
            if math.isnan(d):
                nans += 1
                continue
            if -clearance <= d <= max_intrusion:
                contacts += 1
            if d > worst or not seen:
                worst = d
                seen = True
        z_out[k] = z
        support[k] = contacts * inv_count
        intrusion[k] = worst if seen else np.nan
        unknown[k] = nans * inv_count
        valid[k] = math.isfinite(z)
    return z_out, roll_out, pitch_out, normal_out, support, intrusion, unknown, valid
