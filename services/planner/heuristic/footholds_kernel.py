"""``footholds.could_stand`` compiled (numba): per point, is there a heading at which enough sole samples land on
known cells? Most points settle at their first heading, so the loop stops early where numpy could not."""
from __future__ import annotations

import numpy as np
from numba import njit

from common.terrain.align_kernel import known_cell


@njit(cache=True, nogil=True)
def samples_fit(buf, x, y, du, dv, need):
    """buf: the map's ``sole_buffers()``; x, y: (N,) points; du, dv: (headings, samples) world offsets of the
    sole samples per heading; need: known samples a sole needs. (N,) bool.

    Reference: services.planner.heuristic.footholds:could_stand_reference"""
    n_head, n_samp = du.shape
    out = np.zeros(x.size, np.bool_)
    for i in range(x.size):
        for k in range(n_head):
            hits = 0
            for j in range(n_samp):
                if known_cell(buf, x[i] + du[k, j], y[i] + dv[k, j]):
                    hits += 1
                elif j + 1 - hits > n_samp - need:
                    break
            if hits >= need:
                out[i] = True
                break
    return out
