"""What placing candidate soles on the terrain gives (FootPlacement), and the sole-frame offsets at which a
placement samples the terrain (shared by the map's placement and the planner's sole checks)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class FootPlacement:
    """Result of aligning N candidate soles to the terrain; every field holds one entry per candidate."""

    z: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    normal: np.ndarray
    support: np.ndarray
    max_intrusion: np.ndarray
    unknown_fraction: np.ndarray
    valid_center: np.ndarray

    def __len__(self) -> int:
        return len(self.z)


_OFFSET_CACHE: dict[tuple[float, float, int, int], np.ndarray] = {}


def _sole_offsets(length: float, width: float, nx: int, ny: int) -> np.ndarray:
    """(nx*ny, 2) sole-frame (u, v) sample offsets at the centres of an nx x ny grid over the sole, cached."""
    key = (length, width, nx, ny)
    hit = _OFFSET_CACHE.get(key)
    if hit is None:
        us = (np.arange(nx) + 0.5) / nx * length - 0.5 * length
        vs = (np.arange(ny) + 0.5) / ny * width - 0.5 * width
        uu, vv = np.meshgrid(us, vs, indexing="ij")
        hit = np.column_stack([uu.ravel(), vv.ravel()])
        if len(_OFFSET_CACHE) > 64:
            _OFFSET_CACHE.clear()
        _OFFSET_CACHE[key] = hit
    return hit
