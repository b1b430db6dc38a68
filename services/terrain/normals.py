"""Normals of the map's cells from plane fits (normal_kernels), and the per-cell state the normals keep between
scans of one map."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.terrain.map_window import shift_grid
from common.terrain.terrain_map import ElevationMap
from services.terrain import normal_kernels, refit_policy_kernels

NORMAL_TOLERANCE = 0.5 / 32767  # half the update's normal quantisation step: smaller moves are not resent
REFIT_TILT = 0.006  # slope a plane window may tilt by before the cells reading it are refitted (0.34 deg)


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


def refit_stale_normals(m: ElevationMap, cells: np.ndarray, state: NormalsState, radius: float = 0.07,
                        min_cells: int = 6, edge_band: float = 0.04, edge_rms: float = 0.01, noise: float = 0.002,
                        min_spread: float = 0.25, kink: float = 1.5, agree: float = 2.0,
                        tilt: float = REFIT_TILT) -> int:
    """estimate_normals after a scan that moved `cells` (flat ids), refitting only the cells the scan made stale
    (refit_policy_kernels.stale_cells: the cells it made known, and those reading a plane window that has tilted
    by more than `tilt` since they last read it); the other normals stay within that of a full refit. `state`
    is kept between scans of one map. Returns how many normals moved."""
    k = max(1, int(round(radius / m.resolution)))
    level = state.for_map(m)
    fitted, tilt0, tilt1 = state.refit_layers(m, k)
    stale = refit_policy_kernels.stale_cells(m.height, fitted, m.normal, level, tilt0, tilt1,
                                             np.asarray(cells, np.int64), k, float(m.resolution), float(tilt))
    return int(normal_kernels.refit_cells(m.height, m.normal, level, m.cell_version, m.tile_versions, m.tile_size,
                                          int(m.version), stale, k, float(m.resolution), int(min_cells),
                                          float(edge_band), float(edge_rms), NORMAL_TOLERANCE, float(noise),
                                          float(min_spread), float(kink), float(agree)))


@dataclass
class NormalsState:
    """Per cell, which windows gave its normal (normal_kernels.plane_normals' `level`: 0 radius k, 1 wider or none,
    2 not known) and the height its moves count from (NaN: not counted yet), and the plane windows' tilt since
    their readers were refitted (refit_policy_kernels), for the map they were made on."""

    map_id: str = ""
    level: np.ndarray | None = None
    origin: tuple[float, float] | None = None
    fitted: np.ndarray | None = None
    tilts: tuple[int, np.ndarray, np.ndarray] | None = None  # (k, radius-k lattice, radius-2k lattice)

    def for_map(self, m: ElevationMap) -> np.ndarray:
        if self.map_id != m.map_id or self.level is None or self.level.shape != m.shape or self.origin != m.origin:
            self.map_id, self.origin = m.map_id, m.origin
            self.level = np.full(m.shape, 2, np.uint8)  # not known: refitted as if it read the wide windows
            self.fitted, self.tilts = None, None
        return self.level

    def refit_layers(self, m: ElevationMap, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fitted heights, radius-k tilt lattice, radius-2k tilt lattice) for windows of radius k on `m`."""
        self.for_map(m)
        if self.fitted is None:
            self.fitted = np.full(m.shape, np.nan, np.float32)
        if self.tilts is None or self.tilts[0] != k:
            s0, s1 = refit_policy_kernels.lattice_shape(m.shape, k)
            self.tilts = (k, np.zeros(s0), np.zeros(s1))
        return self.fitted, self.tilts[1], self.tilts[2]

    def follow(self, m: ElevationMap, dr: int, dc: int) -> None:
        """Shift the layers with the map's window, moved by (dr, dc) cells to ``m.origin`` (a tilt lattice the move
        is not a whole number of its steps starts over)."""
        if self.level is not None and self.map_id == m.map_id and self.level.shape == m.shape:
            shift_grid(self.level, dr, dc, 2)
            if self.fitted is not None:
                shift_grid(self.fitted, dr, dc, np.nan)
            if self.tilts is not None:
                for lattice, step in zip(self.tilts[1:], refit_policy_kernels.lattice_spacing(self.tilts[0])):
                    if dr % step or dc % step:
                        lattice[...] = 0.0
                    else:
                        shift_grid(lattice, dr // step, dc // step, 0.0)
            self.origin = m.origin
