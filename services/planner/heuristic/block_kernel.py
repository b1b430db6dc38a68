"""Compiled (numba) block reductions over map grids, run once per request over the search region: the highest
value round each block of cells (the swing clearance's bounds) and each coarse cell's lowest and highest known
height (the admissible heuristic's height bands). numpy's reshapes, pads and repeats of the same cost a few
times more, in temporaries the size of the map crop."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def block_reach_max(a, k):
    """The highest value of ``a`` (2D; NaN wins, as in numpy) over the 3 x 3 blocks of ``k`` x ``k`` cells round
    each cell's block (blocks off the grid left out).

    Reference: services.planner.plugins.swing_clearance:block_reach_max_reference"""
    h, w = a.shape
    hb, wb = -(-h // k), -(-w // k)
    blocks = np.empty((hb, wb), a.dtype)
    for br in range(hb):
        for bc in range(wb):
            m = a[br * k, bc * k]
            for r in range(br * k, min(br * k + k, h)):
                for c in range(bc * k, min(bc * k + k, w)):
                    x = a[r, c]
                    if (x > m or x != x) and m == m:
                        m = x
            blocks[br, bc] = m
    out = np.empty((h, w), a.dtype)
    for br in range(hb):
        for bc in range(wb):
            m = blocks[br, bc]
            for i in range(max(br - 1, 0), min(br + 2, hb)):
                for j in range(max(bc - 1, 0), min(bc + 2, wb)):
                    x = blocks[i, j]
                    if (x > m or x != x) and m == m:
                        m = x
            for r in range(br * k, min(br * k + k, h)):
                for c in range(bc * k, min(bc * k + k, w)):
                    out[r, c] = m
    return out


@njit(cache=True, nogil=True)
def height_bands(height, r0, c0, h, w, k, settle):
    """Per coarse cell of ``k`` x ``k`` map cells, the first at map cell (``r0 * k``, ``c0 * k``), ``h`` x ``w``
    of them: the lowest known height, the highest plus ``settle`` (0 where none is known) and whether any is.

    Reference: services.planner.plugins.informed_heuristic:InformedHeuristic._height_bands_reference"""
    H, W = height.shape
    lo = np.zeros((h, w))
    hi = np.zeros((h, w))
    ok = np.zeros((h, w), np.bool_)
    for i in range(h):
        for j in range(w):
            mn, mx, seen = np.inf, -np.inf, False
            for r in range(max((r0 + i) * k, 0), min((r0 + i) * k + k, H)):
                for c in range(max((c0 + j) * k, 0), min((c0 + j) * k + k, W)):
                    x = height[r, c]
                    if x == x:
                        seen = True
                        mn = min(mn, x)
                        mx = max(mx, x)
            if seen:
                ok[i, j] = True
                lo[i, j] = mn
                hi[i, j] = mx + settle
    return lo, hi, ok
