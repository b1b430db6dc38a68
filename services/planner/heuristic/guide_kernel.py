"""``TerrainGuide.estimate`` compiled (numba): the guide's cost-to-go per candidate. Shared by the Python search
(through the guide) and the compiled search (``fused_expand.expand``)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.numba_math import wrap_angle


@njit(cache=True)
def guide(x, y, yaw, gx, gy, gyaw, dist, heading, use_heading, ox, oy, res, d_other, t_other, has_stance, k):
    """The guide's estimate per candidate. k: (scale, dist_w, step_cost, max_step, max_turn, angle_cost,
    tol_xy, heading_cost, heading_near, unreachable).

    Reference: services.planner.heuristic.guide:TerrainGuide.estimate_reference"""
    m = len(x)
    out = np.empty(m)
    h, w = dist.shape
    for q in range(m):
        c = min(max(int((x[q] - ox) / res), 0), w - 1)
        r = min(max(int((y[q] - oy) / res), 0), h - 1)
        e = math.hypot(x[q] - gx, y[q] - gy)
        d = max(dist[r, c], e)
        turn = abs(wrap_angle(gyaw - yaw[q]))
        pull = 0.0
        if use_heading:
            far = min(max(e / k[8] - 0.5, 0.0), 1.0)
            bearing = heading[r, c]
            if not math.isfinite(bearing):
                bearing = math.atan2(gy - y[q], gx - x[q])
            off = abs(wrap_angle(bearing - yaw[q]))
            turn += far * (off + abs(wrap_angle(gyaw - bearing)) - turn)
            pull = k[7] * far * off
        if has_stance:
            d += d_other
            turn += t_other
        else:
            d, turn = 2.0 * d, 2.0 * turn
        steps = max(d / (2.0 * k[3]), turn / k[4]) + (2.0 if e > k[6] else 1.0)
        val = k[0] * (k[1] * d + k[2] * steps) + k[5] * turn + pull
        out[q] = val if math.isfinite(d) else k[9]
    return out
