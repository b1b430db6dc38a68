"""``footholds.could_stand`` compiled (numba): per point, is there a heading at which enough sole samples land on
known cells? Most points settle at their first heading, so the loop stops early where numpy could not."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def samples_fit(known, fx, fy, du, dv, need):
    """known: (H, W) bool map cells; fx, fy: (N,) points in cell units; du, dv: (headings, samples) sample
    offsets in cell units; need: known samples a sole needs. (N,) bool."""
    h, w = known.shape
    n_head, n_samp = du.shape
    out = np.zeros(fx.size, np.bool_)
    for i in range(fx.size):
        for k in range(n_head):
            hits = 0
            for j in range(n_samp):
                c = int(math.floor(fx[i] + du[k, j]))
                r = int(math.floor(fy[i] + dv[k, j]))
                if 0 <= r < h and 0 <= c < w and known[r, c]:
                    hits += 1
                elif j + 1 - hits > n_samp - need:
                    break
            if hits >= need:
                out[i] = True
                break
    return out
