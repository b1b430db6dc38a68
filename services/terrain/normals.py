"""Normals of the map's cells from plane fits (normal_kernels), and the per-cell state the normals keep between
scans of one map."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.terrain.map_window import shift_grid
from common.terrain.terrain_map import ElevationMap
from services.terrain import normal_kernels

NORMAL_TOLERANCE = 0.5 / 32767  # half the update's normal quantisation step: smaller moves are not resent


def estimate_normals(m: ElevationMap, rows: tuple[int, int], cols: tuple[int, int], radius: float = 0.07,
                     min_cells: int = 6, edge_band: float = 0.04, edge_rms: float = 0.01,
                     cells: np.ndarray | None = None, noise: float = 0.002, min_spread: float = 0.25,
                     kink: float = 1.5, agree: float = 2.0, level: np.ndarray | None = None) -> int:
    """Normals from plane fits over the facet each cell is on (normal_kernels.plane_normals: of the windows of radius
    k = radius / cell around the cell, those that fit it best, wider windows where scan lines are sparse) for
    the cells whose fits read rows x cols.

    At a crest or a toe the normal reads the slope of the facet under the cell, not a blend of both; where a
    fit still leaves more than `edge_rms` of residual (a step edge) the cell is refitted using only the cells
    within `edge_band` of its own height, so a block top keeps a vertical normal up to its edge. A cell whose
    slope no window pins keeps its height and gets no normal (NaN). Cells whose normal moved by more than the
    update's quantisation step are stamped with the map version; returns how many. With `cells` (flat ids of
    the cells that changed) only the cells whose fits read one are refitted; `level` (NormalsState's, kept
    between calls on one map) lets that skip the cells whose normals read only windows near them."""
    k = max(1, int(round(radius / m.resolution)))
    reach = 4 * k  # the farthest cell a normal reads: a radius-2k window centred 2k away
    h, w = m.shape
    r0, r1 = max(rows[0] - reach, 0), min(rows[1] + reach, h)
    c0, c1 = max(cols[0] - reach, 0), min(cols[1] + reach, w)
    if r1 <= r0 or c1 <= c0:
        return 0
    if level is None or level.shape != m.shape:
        level = np.full(m.shape, 2, np.uint8)
    return int(normal_kernels.plane_normals(m.height, m.normal, level, m.cell_version, m.tile_versions, m.tile_size,
                                     int(m.version), r0, r1, c0, c1, k, float(m.resolution), int(min_cells),
                                     float(edge_band), float(edge_rms), NORMAL_TOLERANCE,
                                     np.empty(0, np.int64) if cells is None else np.asarray(cells, np.int64),
                                     float(noise), float(min_spread), float(kink), float(agree)))


@dataclass
class NormalsState:
    """Per cell, which windows gave its normal (normal_kernels.plane_normals' `level`: 0 radius k, 1 wider or none,
    2 not known), for the map it was made on."""

    map_id: str = ""
    level: np.ndarray | None = None
    origin: tuple[float, float] | None = None

    def for_map(self, m: ElevationMap) -> np.ndarray:
        if self.map_id != m.map_id or self.level is None or self.level.shape != m.shape or self.origin != m.origin:
            self.map_id, self.origin = m.map_id, m.origin
            self.level = np.full(m.shape, 2, np.uint8)  # not known: refitted as if it read the wide windows
        return self.level

    def follow(self, m: ElevationMap, dr: int, dc: int) -> None:
        """Shift the levels with the map's window, moved by (dr, dc) cells to ``m.origin``."""
        if self.level is not None and self.map_id == m.map_id and self.level.shape == m.shape:
            shift_grid(self.level, dr, dc, 2)
            self.origin = m.origin
