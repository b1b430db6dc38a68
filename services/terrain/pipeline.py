"""The terrain fusion algorithms: validate, crop, voxel filter, outlier removal, top-surface fusion, normals.

Each stage is a plain function on a PointBatch (or the map) so it runs without Zenoh; plugins.py wraps them
as plugins and ``Pipeline`` runs an ordered list of those plugins.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.terrain.map_window import shift_cells, shift_grid
from common.terrain.terrain_map import ElevationMap
from services.terrain import filter_kernels, fusion_kernels, voxel_kernels
from services.terrain.normals import estimate_normals

MAX_POINTS_DEFAULT = 2_000_000
_NONE_F, _NONE_I = np.empty(0), np.empty(0, np.int64)  # what a kernel gets for a batch's absent weights or cells


class PointCloudError(ValueError):
    """A point cloud that cannot be used at all (wrong dtype or shape, too large)."""


@dataclass
class PointBatch:
    """Points on their way through the pipeline (column-major (3, N): x, y, z rows, which keeps selections and
    gathers contiguous), with the weight (raw point count) each one stands for."""

    xyz: np.ndarray
    origin: np.ndarray
    stamp: float
    weights: np.ndarray | None = None
    cells: np.ndarray | None = None  # flat map cell per point, set by stages that sort by (cell, z)
    stats: dict[str, int] = field(default_factory=dict)
    heading: float | None = None  # sensor yaw in the world, when the sender knows it
    footprint: float | None = None  # rad one return averages over (beam divergence), when the sender says

    def __len__(self) -> int:
        return self.xyz.shape[1]

    @property
    def points(self) -> np.ndarray:
        """(N, 3) view of the points."""
        return self.xyz.T

    def select(self, mask: np.ndarray) -> PointBatch:
        """The batch restricted to a boolean mask (keeps order)."""
        has_w, has_c = self.weights is not None, self.cells is not None
        xyz, w, c = filter_kernels.select_points(self.xyz, self.weights if has_w else _NONE_F, has_w,
                                                 self.cells if has_c else _NONE_I, has_c,
                                                 np.asarray(mask, np.bool_))
        return PointBatch(xyz, self.origin, self.stamp, w if has_w else None, c if has_c else None, self.stats,
                          self.heading, self.footprint)

    def weight_array(self) -> np.ndarray:
        return np.ones(len(self)) if self.weights is None else self.weights


@dataclass
class FusionResult:
    """What one scan changed in the map."""

    cells_updated: int = 0
    rows: tuple[int, int] = (0, 0)
    cols: tuple[int, int] = (0, 0)
    version: int = 0
    cells: np.ndarray | None = None  # flat ids of the cells the fusion wrote
    moved: np.ndarray | None = None  # those whose height moved enough to refit the normals around them

    @property
    def changed(self) -> bool:
        return self.cells_updated > 0


def validate_points(points: Any, max_points: int = MAX_POINTS_DEFAULT) -> tuple[np.ndarray, int]:
    """(finite points as float64 (3, N), number of non-finite rows dropped); PointCloudError on unusable input."""
    a = np.asarray(points)
    if a.dtype.kind != "f":
        raise PointCloudError(f"points must be float32 or float64, got {a.dtype.name}")
    if a.ndim != 2 or a.shape[1] != 3:
        raise PointCloudError(f"points must have shape (N, 3), got {list(a.shape)}")
    if a.shape[0] > max_points:
        raise PointCloudError(f"{a.shape[0]} points exceed the limit of {max_points} per scan")
    xyz = np.array(a.T, dtype=np.float64, order="C")
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(xyz[0] + xyz[1] + xyz[2])  # NaN and inf propagate through the sum
    bad = int(len(finite) - np.count_nonzero(finite))
    return (xyz[:, finite] if bad else xyz), bad


def make_batch(points: Any, origin: Any, stamp: float | None = None,
               max_points: int = MAX_POINTS_DEFAULT, heading: float | None = None,
               footprint: float | None = None) -> PointBatch:
    """A validated batch; non-finite points are dropped and counted in stats['nonfinite']."""
    pts, bad = validate_points(points, max_points)
    o = np.asarray(origin, np.float64).reshape(-1)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise PointCloudError("origin must be 3 finite numbers")
    if heading is not None and not np.isfinite(heading):
        raise PointCloudError("heading must be finite")
    if footprint is not None and not 0.0 < footprint <= 0.5:
        raise PointCloudError("footprint must be in (0, 0.5] rad")
    return PointBatch(pts, o, time.time() if stamp is None else float(stamp),
                      stats={"points_in": pts.shape[1] + bad, "nonfinite": bad},
                      heading=None if heading is None else float(heading),
                      footprint=None if footprint is None else float(footprint))


def crop_roi(batch: PointBatch, center_xy: tuple[float, float] | None, radius: float,
             z_min: float, z_max: float, max_range: float | None = None, lateral: float | None = None,
             forward_offset: float = 0.0, min_range: float = 0.0) -> PointBatch:
    """Keep points in the horizontal region of interest, with z in origin_z + [z_min, z_max] and a range from the
    sensor in [min_range, max_range] (returns close to the sensor are dust or the robot, not terrain).

    With the sensor's heading known (and `lateral` given) the region is an ellipse ahead of the sensor:
    centred `forward_offset` along the heading, semi-axes `radius` (forward) and `lateral`; otherwise a
    circle of `radius` around `center_xy` (default: the sensor origin)."""
    ox, oy, oz = (float(v) for v in batch.origin)
    ellipse = bool(batch.heading is not None and lateral and center_xy is None)
    ch, sh = (np.cos(batch.heading), np.sin(batch.heading)) if ellipse else (1.0, 0.0)
    cx, cy = (ox, oy) if center_xy is None else (float(center_xy[0]), float(center_xy[1]))
    keep = filter_kernels.roi_mask(batch.xyz, ox, oy, oz, ellipse, float(ch), float(sh), float(forward_offset),
                            float(radius), float(lateral or 0.0), cx, cy, float(z_min), float(z_max),
                            -1.0 if max_range is None else float(max_range), float(min_range))
    out = batch.select(keep)
    out.stats["roi_kept"] = len(out)
    return out


def crop_to_map(batch: PointBatch, m: ElevationMap) -> PointBatch:
    """Drop points outside the map's extent (counted in stats['outside_map'])."""
    x, y = batch.xyz[0], batch.xyz[1]
    x0, x1 = m.x_range
    y0, y1 = m.y_range
    keep = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    if keep.all():
        return batch
    out = batch.select(keep)
    out.stats["outside_map"] = out.stats.get("outside_map", 0) + int(len(batch) - len(out))
    return out


def _cells_of(m: ElevationMap, xyz: np.ndarray) -> np.ndarray:
    r, c, _ = m.cell_index(xyz[0], xyz[1])
    np.clip(r, 0, m.shape[0] - 1, out=r)
    np.clip(c, 0, m.shape[1] - 1, out=c)
    return r * m.shape[1] + c


def voxel_filter(batch: PointBatch, m: ElevationMap, leaf_z: float = 0.02) -> PointBatch:
    """Average points per (map cell x leaf_z) voxel; the result is sorted by (cell, z) and weighted by count.

    Points outside the map are dropped first (counted in stats['outside_map'])."""
    if len(batch) == 0:
        return batch
    has_w = batch.weights is not None
    w = batch.weights if has_w else np.empty(0)
    cent, sw, cells, outside = voxel_kernels.voxel_grid(batch.xyz, w, has_w, m.origin[0], m.origin[1],
                                                  1.0 / m.resolution, m.shape[0], m.shape[1], float(leaf_z))
    if outside:
        batch.stats["outside_map"] = batch.stats.get("outside_map", 0) + int(outside)
    out = PointBatch(cent, batch.origin, batch.stamp, sw, cells, batch.stats, batch.heading,
                     batch.footprint)
    out.stats["voxels"] = len(out)
    return out


def remove_outliers(batch: PointBatch, cell_size: float = 0.06, min_neighbors: float = 3.0,
                    max_cells: int = 4_000_000) -> PointBatch:
    """Drop isolated points: fewer than `min_neighbors` other points in the surrounding 3x3x3 coarse cells."""
    n = len(batch)
    if n == 0:
        return batch
    has_w = batch.weights is not None
    neighbors = filter_kernels.grid_neighbors(np.ascontiguousarray(batch.xyz), batch.weights if has_w else np.empty(0), has_w,
                                       float(cell_size), int(max_cells))
    keep = neighbors >= min_neighbors - 1e-3
    out = batch.select(keep)
    out.stats["outliers"] = out.stats.get("outliers", 0) + int(n - len(out))
    return out


def _sorted_by_cell(batch: PointBatch, m: ElevationMap) -> PointBatch:
    """The batch with map cells, sorted by (cell, z) (as the voxel filter leaves it); points off the map go."""
    if batch.cells is not None:
        return batch
    batch = crop_to_map(batch, m)
    cells = _cells_of(m, batch.xyz)
    order = np.lexsort((batch.xyz[2], cells))
    return PointBatch(np.ascontiguousarray(batch.xyz[:, order]), batch.origin, batch.stamp,
                      None if batch.weights is None else batch.weights[order], cells[order], batch.stats,
                      batch.heading, batch.footprint)


def remove_unsupported(batch: PointBatch, m: ElevationMap, radius: float = 0.04, dz: float = 0.04,
                       min_support: int = 2, wall_band: float = 0.05, wall_fraction: float = 0.35,
                       wall_cut: float = np.inf) -> PointBatch:
    """Drop points that stand alone at their height (dust, spikes): a cell's top needs `min_support` cells
    within `radius` holding a point or a mapped height within `dz` of it (or its own mapped height there).
    First, cells that hold a wall face (filter_kernels.wall_cells) are dropped for this scan: their top is a side's
    upper rim spilled beside an edge, not a surface. A face whose top comes within 2 * `wall_band` of `wall_cut`
    (relative to the sensor, the crop's upper cut) is a wall rising out of view and stays: it is an obstacle."""
    if len(batch) == 0:
        return batch
    batch = _sorted_by_cell(batch, m)
    if wall_fraction > 0:
        walls = filter_kernels.wall_cells(np.ascontiguousarray(batch.xyz[2]), batch.weight_array(), batch.cells,
                                   float(wall_band), float(wall_fraction),
                                   float(batch.origin[2]) + float(wall_cut) - 2.0 * float(wall_band))
        if not walls.all():
            n = len(batch)
            batch = batch.select(walls)
            batch.stats["wall_cells"] = batch.stats.get("wall_cells", 0) + int(n - len(batch))
    keep = filter_kernels.surface_support(np.ascontiguousarray(batch.xyz[2]), batch.cells, m.height,
                                   max(1, int(round(radius / m.resolution))), float(dz), int(min_support))
    out = batch.select(keep)
    out.stats["unsupported"] = out.stats.get("unsupported", 0) + int(len(batch) - len(out))
    return out


def remove_veil(batch: PointBatch, m: ElevationMap, jump: float = 0.02, eps: float = 0.02,
                footprint: float = 0.005, max_walk: float = 1.5) -> PointBatch:
    """Drop mixed pixels and returns from behind a surface: points whose ray from the sensor passes within
    one return's footprint (the batch's, else the given one) at that range of a surface of this scan standing
    more than `jump` above them, or below it. Points in such a surface's shadow become unknown, not veil."""
    if len(batch) == 0:
        return batch
    batch = _sorted_by_cell(batch, m)
    delta = batch.footprint if batch.footprint is not None else footprint
    ox, oy, oz = (float(v) for v in batch.origin)
    keep = filter_kernels.veil_mask(np.ascontiguousarray(batch.xyz), batch.cells, m.shape[1], m.origin[0], m.origin[1],
                             m.resolution, ox, oy, oz, float(jump), float(eps), float(delta), float(max_walk))
    out = batch.select(keep)
    out.stats["veil"] = out.stats.get("veil", 0) + int(len(batch) - len(out))
    return out


@dataclass
class FusionState:
    """Per-cell bookkeeping of the fusion that is not part of the map: consecutive contradicting scans, and the
    height of a weakly seen higher surface waiting for the next scan to confirm it."""

    map_id: str = ""
    misses: np.ndarray | None = None
    pending: np.ndarray | None = None
    origin: tuple[float, float] | None = None

    def for_map(self, m: ElevationMap) -> tuple[np.ndarray, np.ndarray]:
        if self.map_id != m.map_id or self.misses is None or self.misses.shape != m.shape or self.origin != m.origin:
            self.map_id, self.origin = m.map_id, m.origin
            self.misses = np.zeros(m.shape, np.uint8)
            self.pending = np.full(m.shape, np.nan, np.float32)
        return self.misses, self.pending

    def follow(self, m: ElevationMap, dr: int, dc: int) -> None:
        """Shift the bookkeeping with the map's window, moved by (dr, dc) cells to ``m.origin``."""
        if self.misses is not None and self.map_id == m.map_id and self.misses.shape == m.shape:
            shift_grid(self.misses, dr, dc, 0)
            shift_grid(self.pending, dr, dc, np.nan)
            self.origin = m.origin


def fuse_top_surface(m: ElevationMap, batch: PointBatch, state: FusionState | None = None, band: float = 0.05,
                     sensor_sigma: float = 0.01, gate_sigma: float = 3.0, gate_abs: float = 0.03,
                     min_variance: float = 4e-6, clear_after: int = 3, min_weight: float = 1.0,
                     normal_trigger: float = 0.002, confirm_weight: float = 3.0,
                     confirm_new: float = 1.0) -> FusionResult:
    """Fuse points into the top supporting surface per cell: mean of the points within `band` of the cell's top.

    A higher surface replaces the cell at once, a consistent one is averaged in by inverse variance, a lower
    one only after `clear_after` consecutive contradicting scans (so a partial view never erodes a block top).
    A higher surface seen on fewer than `confirm_weight` points (`confirm_new` in a cell not known yet) waits
    for the next scan to confirm it.
    Cells whose height moved by more than `normal_trigger` are listed in the result's `moved` (normals are
    refitted around those only: re-averaging noise below that does not tilt a plane fit measurably).
    """
    state = state or FusionState()
    if batch.cells is None:
        batch = crop_to_map(batch, m)
    if len(batch) == 0:
        return FusionResult(version=m.version)
    p = batch.xyz
    w = batch.weight_array()
    if batch.cells is not None:
        cells, z = batch.cells, p[2]
    else:
        cells = _cells_of(m, p)
        order = np.lexsort((p[2], cells))
        cells, z, w = cells[order], p[2][order], w[order]
    misses, pending = state.for_map(m)
    version = m.version + 1
    changed, moved = fusion_kernels.fuse_cells(np.ascontiguousarray(cells, np.int64), np.ascontiguousarray(z, np.float64),
                                 np.ascontiguousarray(w, np.float64), m.height, m.variance, m.stamp, misses,
                                 pending, m.cell_version, m.tile_versions, m.tile_size, version,
                                 float(batch.stamp), band, sensor_sigma ** 2, gate_sigma, gate_abs, min_variance,
                                 int(clear_after), min_weight, normal_trigger, float(confirm_weight),
                                 float(confirm_new))
    if changed.size == 0:
        return FusionResult(version=m.version)
    m.version = version
    rows, cols = np.divmod(changed, m.shape[1])
    batch.stats["cells_updated"] = int(changed.size)
    return FusionResult(int(changed.size), (int(rows.min()), int(rows.max()) + 1),
                        (int(cols.min()), int(cols.max()) + 1), version, changed, moved)


@dataclass
class ScanReport:
    """What processing one scan did: point counts per stage, cells changed, new map version, time taken."""

    stats: dict[str, int]
    result: FusionResult
    duration_ms: float

    @property
    def points_in(self) -> int:
        return int(self.stats.get("points_in", 0))

    @property
    def points_kept(self) -> int:
        return int(self.stats.get("points_kept", 0))


class Pipeline:
    """Runs stages in order: point filters (``filter``), then the fusion (``fuse``), then map updaters (``update``)."""

    def __init__(self, stages: list[Any], max_points: int = MAX_POINTS_DEFAULT):
        self.filters = [s for s in stages if hasattr(s, "filter")]
        fusions = [s for s in stages if hasattr(s, "fuse")]
        if len(fusions) != 1:
            raise ValueError(f"a terrain pipeline needs exactly one fusion stage, got {len(fusions)}")
        self.fusion = fusions[0]
        self.updaters = [s for s in stages if hasattr(s, "update")]
        self.max_points = max_points

    def process(self, m: ElevationMap, points: Any, origin: Any, stamp: float | None = None,
                heading: float | None = None, footprint: float | None = None, window: Any = None) -> ScanReport:
        """Fuse one scan (world points, sensor origin, optional sensor yaw and beam footprint) into `m`, first
        moving `m` where a rolling `window` (services.terrain.rolling) says; raises PointCloudError (map
        unchanged) on unusable input."""
        t0 = time.perf_counter()
        batch = make_batch(points, origin, stamp, self.max_points, heading, footprint)
        target = window.target(m, batch.origin, batch.xyz) if window is not None else None
        if target is not None and self.move(m, target, batch.stamp):
            batch.stats["moved"] = 1
        for f in self.filters:
            if len(batch) == 0:
                break
            batch = f.filter(batch, m)
        batch.stats["points_kept"] = int(batch.weight_array().sum()) if len(batch) else 0
        result = self.fusion.fuse(m, batch) if len(batch) else FusionResult(version=m.version)
        for u in self.updaters:
            u.update(m, result)
        return ScanReport(dict(batch.stats), result, (time.perf_counter() - t0) * 1000.0)

    def move(self, m: ElevationMap, origin: tuple[float, float], stamp: float = 0.0) -> bool:
        """Move `m`'s window to `origin` (whole tiles away) and every stage's per-cell state with it."""
        old = m.origin
        if not m.move(origin, stamp):
            return False
        dr, dc = shift_cells(old, m.origin, m.resolution, m.tile_size)
        for s in (*self.filters, self.fusion, *self.updaters):
            if hasattr(s, "moved"):
                s.moved(m, dr, dc)
        return True


def warm_up() -> float:
    """Compile the numba kernels with the argument types a real map gives them; returns the seconds it took."""
    t0 = time.perf_counter()
    m = ElevationMap.empty(0.02, (0.0, 0.4), (0.0, 0.4))
    g = np.linspace(0.01, 0.39, 12)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel(), 0.01 * xx.ravel()])
    for heading in (None, 0.0):
        batch = crop_roi(make_batch(pts, [0.2, 0.2, 1.0], 0.0, heading=heading), None, 4.0, -3.0, -0.2, 8.0,
                         3.0 if heading is not None else None, 0.0)
        batch = remove_outliers(voxel_filter(batch, m), 0.06, 1.0)
        batch = remove_veil(remove_unsupported(batch, m, min_support=1), m)
        result = fuse_top_surface(m, batch)
        estimate_normals(m, result.rows, result.cols, cells=result.moved)
        estimate_normals(m, result.rows, result.cols)
    return time.perf_counter() - t0
