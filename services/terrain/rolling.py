"""The robot-centred rolling map: when the terrain service's window moves with the sensor (``terrain/map/mode:
rolling``, the default) and where to.

The window is ``terrain/map/size`` metres (whole cells) and moves in whole tiles, so tile boundaries stay fixed in
the world. Before a scan is fused the window re-centres on the scan's sensor origin when the sensor has strayed
more than ``terrain/map/recenter`` from its centre (per axis; at least half a tile, so a sensor standing on a
tile boundary never makes it swing to and fro), or when the scan holds points within reach of the sensor (the
half window less half a tile: what a re-centred window always holds) that the window misses. So nothing near the
robot is lost, and the scan that moved the window is fused into the moved one.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.terrain.map_window import centred_origin, window_origin
from common.terrain.terrain_map import ElevationMap

MODES = ("rolling", "fixed")


@dataclass(frozen=True)
class RollingWindow:
    """A window of ``size`` metres (x, y) that re-centres on the sensor past ``recenter`` metres."""

    size: tuple[float, float] = (12.0, 12.0)
    recenter: float = 1.0

    @classmethod
    def from_params(cls, params: Any) -> RollingWindow | None:
        """The window of the parameters ``terrain/map/{mode,size,recenter}``; None in fixed mode (the map stays on
        ``terrain/map/x_range`` x ``y_range``). ValueError on a bad mode or size."""
        mode = str(params.get("terrain/map/mode", "rolling"))
        if mode not in MODES:
            raise ValueError(f"terrain/map/mode must be one of {', '.join(MODES)}, got {mode!r}")
        if mode == "fixed":
            return None
        size = [float(v) for v in params.get("terrain/map/size", [12.0, 12.0])]
        recenter = float(params.get("terrain/map/recenter", 1.0))
        if len(size) != 2 or min(size) <= 0 or recenter < 0:
            raise ValueError("terrain/map/size must be two positive lengths and terrain/map/recenter >= 0")
        return cls((size[0], size[1]), recenter)

    def empty_map(self, resolution: float, tile_size: int, x: float = 0.0, y: float = 0.0) -> ElevationMap:
        """An all-unknown window on the world's tile grid, centred as near (x, y) as whole tiles allow."""
        (ox, oy), (h, w) = window_origin(self.size, resolution, tile_size, x, y)
        return ElevationMap.empty(resolution, (ox, ox + w * resolution), (oy, oy + h * resolution), tile_size)

    def fits(self, m: ElevationMap, resolution: float, tile_size: int) -> bool:
        """Whether ``m`` is a window of this size at this resolution and tile size (so it can go on moving)."""
        _, shape = window_origin(self.size, resolution, tile_size, 0.0, 0.0)
        return abs(m.resolution - resolution) <= 1e-12 and m.tile_size == tile_size and m.shape == shape

    def target(self, m: ElevationMap, origin: Any, xyz: np.ndarray) -> tuple[float, float] | None:
        """The origin ``m`` should move to before fusing a scan taken from sensor ``origin`` with points ``xyz``
        ((3, N) world x, y, z), or None to stay."""
        sx, sy = float(origin[0]), float(origin[1])
        new = centred_origin(m.origin, m.shape, m.resolution, m.tile_size, sx, sy)
        if new == m.origin:
            return None
        res, h, w = m.resolution, m.shape[0], m.shape[1]
        tile = m.tile_size * res
        cx, cy = m.origin[0] + 0.5 * w * res, m.origin[1] + 0.5 * h * res
        if max(abs(sx - cx), abs(sy - cy)) > max(self.recenter, 0.5 * tile + res):
            return new
        reach = 0.5 * min(h, w) * res - 0.5 * tile
        (x0, x1), (y0, y1) = m.x_range, m.y_range
        if reach <= 0 or (sx - reach >= x0 and sx + reach < x1 and sy - reach >= y0 and sy + reach < y1):
            return None
        x, y = xyz[0], xyz[1]
        near = (np.abs(x - sx) <= reach) & (np.abs(y - sy) <= reach)
        missed = near & ((x < x0) | (x >= x1) | (y < y0) | (y >= y1))
        return new if missed.any() else None
