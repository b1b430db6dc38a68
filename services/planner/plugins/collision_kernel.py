"""``UpperBodyCollisionCheck``'s terrain check compiled (numba): no sampled terrain above the body's lowest point.
Shared by the Python search (through the plugin) and the compiled search (``fused_expand._clear``)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _height(hpad, inv, ox, oy, px, py):
    """The height at one point: bilinear where the four cells are known, else the cell, else NaN.

    Reference: common.terrain.terrain_map:ElevationMap.heights_at"""
    h, w = hpad.shape[0] - 2, hpad.shape[1] - 2
    gx, gy = (px - ox) * inv, (py - oy) * inv
    cx, cy = int(math.floor(gx)), int(math.floor(gy))
    cx = w if cx < 0 or cx > w else cx
    cy = h if cy < 0 or cy > h else cy
    fx, fy = math.floor(gx + 0.5), math.floor(gy + 0.5)
    tx, ty = gx + 0.5 - fx, gy + 0.5 - fy
    bx, by = int(fx), int(fy)
    bx = w if bx < 0 or bx > w else bx
    by = h if by < 0 or by > h else by
    v = ((1 - tx) * (1 - ty) * hpad[by, bx] + tx * (1 - ty) * hpad[by, bx + 1]
         + (1 - tx) * ty * hpad[by + 1, bx] + tx * ty * hpad[by + 1, bx + 1])
    if math.isfinite(v):
        return v
    return hpad[cy + 1, cx + 1]


def cell_block_max(hpad: np.ndarray) -> np.ndarray:
    """(H + 1, W + 1) highest known height of each 2 x 2 block of ``hpad`` (-inf where none is known): a
    bound on ``_height`` at any point whose bilinear cells are that block (its fallback cell is one of them)."""
    with np.errstate(invalid="ignore"):
        q = np.stack([hpad[:-1, :-1], hpad[1:, :-1], hpad[:-1, 1:], hpad[1:, 1:]])
        return np.where(np.isnan(q), -np.inf, q).max(axis=0)


def box_window_max(bmax: np.ndarray, u: np.ndarray, v: np.ndarray, inv: float) -> tuple[np.ndarray, int]:
    """(``bmax`` maximum-filtered over a square of half-width r, r): r block cells reach every sample of a box
    (offsets u, v round its centre, 1 / resolution ``inv``), so one read at the centre bounds the whole box."""
    from scipy import ndimage
    r = int(math.ceil(float(np.hypot(u, v).max(initial=0.0)) * inv)) + 1
    return ndimage.maximum_filter(bmax, size=2 * r + 1, mode="nearest"), r


#: ``box_clear``'s ``ex`` that leaves out nothing
NO_EXCLUSION = np.array([0.0, 0.0, 0.0, -1.0, -1.0])


@njit(cache=True)
def box_clear(hpad, bmax, wmax, r, inv, ox, oy, cx, cy, yaw, u, v, limit, ex):
    """Per box (centre cx, cy, heading yaw, sample offsets u, v in its frame): no sampled terrain above
    ``limit`` (the upper-body check against the terrain). ``wmax`` (``box_window_max``) bounds a whole box
    away from the map's edges with one read, ``bmax`` (``cell_block_max``) each sample; only samples whose
    bound exceeds the limit are interpolated, so the answer is the same. Samples inside the box ``ex`` (x, y,
    yaw, half length, half width; a negative half length: none) are left out: where the body stands now.

    Reference: services.planner.plugins.collision:boxes_clear_reference"""
    m = len(cx)
    out = np.ones(m, np.bool_)
    h, w = hpad.shape[0] - 2, hpad.shape[1] - 2
    for i in range(m):
        lim = limit[i]
        gx = int(math.floor((cx[i] - ox) * inv + 0.5))
        gy = int(math.floor((cy[i] - oy) * inv + 0.5))
        if gx - r >= 0 and gx + r <= w and gy - r >= 0 and gy + r <= h and wmax[gy, gx] <= lim:
            continue
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        ec, es = math.cos(ex[2]), math.sin(ex[2])
        for k in range(len(u)):
            px, py = cx[i] + c * u[k] - s * v[k], cy[i] + s * u[k] + c * v[k]
            if ex[3] >= 0.0:
                du, dv = px - ex[0], py - ex[1]
                if abs(ec * du + es * dv) <= ex[3] and abs(-es * du + ec * dv) <= ex[4]:
                    continue
            bx = int(math.floor((px - ox) * inv + 0.5))
            by = int(math.floor((py - oy) * inv + 0.5))
            bx = w if bx < 0 or bx > w else bx
            by = h if by < 0 or by > h else by
            if bmax[by, bx] <= lim:
                continue
            if _height(hpad, inv, ox, oy, px, py) > lim:
                out[i] = False
                break
    return out
