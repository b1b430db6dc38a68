"""The supported part of a sole as a polygon in the foot frame (x forward, y left), from the sole's contact samples.

A sole is judged on an nx x ny grid of samples, one at the centre of each cell of the sole
(``foot_placement._sole_offsets``); the supported part is the convex hull of the cells whose sample is in
contact, so a fully supported sole gives the whole sole and a sole half over an edge about half of it. A
walking controller keeps its centre of pressure inside.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from common.terrain.foot_placement import _sole_offsets


def sole_contacts(terrain: Any, position: Any, rotation: Any, foot_size: tuple[float, float],
                  clearance: float, max_intrusion: float, samples: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(contact, known), each (N, nx, ny), of the sole samples of N placed soles on an ElevationMap
    (``position`` (N, 3), ``rotation`` (N, 3, 3) sole-to-world), by ``align_feet``'s rule: in contact where the
    height of the cell under the sample lies within ``clearance`` below it and at most ``max_intrusion`` above;
    an unknown cell, or one off the map, is no contact."""
    pos = np.asarray(position, np.float64).reshape(-1, 3)
    rot = np.asarray(rotation, np.float64).reshape(-1, 3, 3)
    nx, ny = int(samples[0]), int(samples[1])
    uv = _sole_offsets(float(foot_size[0]), float(foot_size[1]), nx, ny)
    pts = np.einsum("nij,sj->nsi", rot[:, :, :2], uv) + pos[:, None, :]  # (N, S, 3)
    r, c, inside = terrain.cell_index(pts[..., 0], pts[..., 1])
    h, w = terrain.shape
    height = np.where(inside, terrain.height[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)], np.nan)
    diff = height - pts[..., 2]
    with np.errstate(invalid="ignore"):
        contact = (diff >= -clearance) & (diff <= max_intrusion)
    shape = (len(pos), nx, ny)
    return contact.reshape(shape), np.isfinite(diff).reshape(shape)


def whole_sole(length: float, width: float) -> list[list[float]]:
    """The sole's rectangle, counter-clockwise from the front right corner."""
    a, b = 0.5 * float(length), 0.5 * float(width)
    return [[a, -b], [a, b], [-a, b], [-a, -b]]


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of (K, 2) points, counter-clockwise, without collinear points (Andrew's monotone chain)."""
    pts = np.unique(points, axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 1e-12:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def contact_polygon(contact: np.ndarray, length: float, width: float) -> list[list[float]]:
    """The convex hull of the supported cells of a sole: ``contact`` is the (nx * ny,) contact flag of each
    sample in ``_sole_offsets`` order (u major), or (nx, ny); empty when no sample is in contact."""
    c = np.asarray(contact, bool)
    if c.ndim == 1:
        raise ValueError("contact must be (nx, ny): the sample grid's shape is needed")
    nx, ny = c.shape
    if c.all():
        return whole_sole(length, width)
    cols = np.flatnonzero(c.any(axis=1))
    if not len(cols):
        return []
    du, dv = length / nx, width / ny
    lo = c[cols].argmax(axis=1)
    hi = ny - 1 - c[cols, ::-1].argmax(axis=1)
    u0 = -0.5 * length + cols * du
    v0 = -0.5 * width + lo * dv
    v1 = -0.5 * width + (hi + 1) * dv
    corners = np.concatenate([np.column_stack([u0, v0]), np.column_stack([u0 + du, v0]),
                              np.column_stack([u0, v1]), np.column_stack([u0 + du, v1])])
    hull = _hull(np.round(corners, 12))
    return [[float(x), float(y)] for x, y in hull]


def polygon_area(polygon: list[list[float]]) -> float:
    """Area of a simple polygon (shoelace; positive when counter-clockwise)."""
    if len(polygon) < 3:
        return 0.0
    p = np.asarray(polygon, np.float64)
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
