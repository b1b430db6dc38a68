"""Compiled (numba) look-ups in the placement store: request cell keys to store keys, what still needs placing,
and the stored placements gathered back, each one pass instead of a dozen small numpy calls per expansion."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def lookup(ck, bins, req_w, dx, dy, w, placed, dirty):
    """(store keys, needs placing) of request cell keys: a cell needs placing when it was never placed or the
    terrain under it changed after (its stamp is below its (x, y) cell's dirty stamp).

    Reference: services.planner.placement.store:lookup_reference"""
    n = ck.size
    wk = np.empty(n, np.int64)
    todo = np.empty(n, np.bool_)
    for i in range(n):
        rest, ib = divmod(ck[i], bins)
        iy, ix = divmod(rest, req_w)
        k = ((iy + dy) * w + ix + dx) * bins + ib
        if k < 0 or k >= placed.size:  # numba does not check bounds: a region past the store is a bug, not UB
            raise IndexError("a lattice cell lies outside the placement store")
        wk[i] = k
        todo[i] = placed[k] < dirty[k // bins]
    return wk, todo


@njit(cache=True, nogil=True)
def put(values, placed, keys, stamp, z, valid, roll, pitch, support, unknown, intrusion):
    """Store new placements (z NaN where the placement is invalid) under ``keys``, stamped ``stamp``.

    Reference: services.planner.placement.store:put_reference"""
    for i in range(keys.size):
        k = keys[i]
        values[k, 0] = z[i] if valid[i] else np.nan
        values[k, 1] = roll[i]
        values[k, 2] = pitch[i]
        values[k, 3] = support[i]
        values[k, 4] = unknown[i]
        values[k, 5] = intrusion[i]
        placed[k] = stamp


@njit(cache=True, nogil=True)
def gather(values, keys):
    """(z, roll, pitch, support, unknown, intrusion, valid) of the stored placements under ``keys``.

    Reference: services.planner.placement.store:gather_reference"""
    n = keys.size
    out = np.empty((6, n))
    valid = np.empty(n, np.bool_)
    for i in range(n):
        for f in range(6):
            out[f, i] = values[keys[i], f]
        valid[i] = math.isfinite(out[0, i])
    return out[0], out[1], out[2], out[3], out[4], out[5], valid


@njit(cache=True, nogil=True)
def invalidate(dirty, tiles, cv, mh, mw, since, ts, ox, oy, res, margin, cell, ix0, iy0, stamp):
    """Stamp ``dirty`` (the store's (rows, columns) of lattice cells) over every cell whose sole may touch a map
    cell changed after ``since``: per changed tile (``tiles``: (K, 2) row, column), the box round the cells in it
    that changed (``cv``: the map's cell versions, (0, 0) for whole tiles), grown by ``margin`` metres; the map
    has ``mh`` x ``mw`` cells.

    Reference: services.planner.placement.store:invalidate_reference"""
    height, width = dirty.shape
    whole = cv.shape[0] == 0
    for k in range(tiles.shape[0]):
        ra, ca = tiles[k, 0] * ts, tiles[k, 1] * ts
        rb, cb = min(ra + ts, mh), min(ca + ts, mw)
        if not whole:
            r_lo, r_hi, c_lo, c_hi = rb, ra - 1, cb, ca - 1
            for r in range(ra, rb):
                for c in range(ca, cb):
                    if cv[r, c] > since:
                        r_lo, r_hi = min(r_lo, r), max(r_hi, r)
                        c_lo, c_hi = min(c_lo, c), max(c_hi, c)
            if r_hi < r_lo:
                continue
            ra, rb, ca, cb = r_lo, r_hi + 1, c_lo, c_hi + 1
        x0 = ox + ca * res - margin
        x1 = ox + cb * res + margin
        y0 = oy + ra * res - margin
        y1 = oy + rb * res + margin
        c0 = max(int(math.floor(x0 / cell)) - ix0, 0)
        c1 = min(int(math.ceil(x1 / cell)) - ix0 + 1, width)
        r0 = max(int(math.floor(y0 / cell)) - iy0, 0)
        r1 = min(int(math.ceil(y1 / cell)) - iy0 + 1, height)
        for r in range(r0, r1):
            for c in range(c0, c1):
                dirty[r, c] = stamp
