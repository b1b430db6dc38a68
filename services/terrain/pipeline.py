"""The terrain fusion algorithms: validate, crop, voxel filter, outlier removal, top-surface fusion, normals.

Each stage is a plain function on a PointBatch (or the map) so it runs without Zenoh; plugins.py wraps them
as plugins and ``Pipeline`` runs an ordered list of those plugins.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from common.terrain.terrain_map import ElevationMap

MAX_POINTS_DEFAULT = 2_000_000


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

    def __len__(self) -> int:
        return self.xyz.shape[1]

    @property
    def points(self) -> np.ndarray:
        """(N, 3) view of the points."""
        return self.xyz.T

    def select(self, mask: np.ndarray) -> "PointBatch":
        """The batch restricted to a boolean mask (keeps order)."""
        return PointBatch(self.xyz[:, mask], self.origin, self.stamp,
                          None if self.weights is None else self.weights[mask],
                          None if self.cells is None else self.cells[mask], self.stats, self.heading)

    def weight_array(self) -> np.ndarray:
        return np.ones(len(self)) if self.weights is None else self.weights


@dataclass
class FusionResult:
    """What one scan changed in the map."""

    cells_updated: int = 0
    rows: tuple[int, int] = (0, 0)
    cols: tuple[int, int] = (0, 0)
    version: int = 0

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
               max_points: int = MAX_POINTS_DEFAULT, heading: float | None = None) -> PointBatch:
    """A validated batch; non-finite points are dropped and counted in stats['nonfinite']."""
    pts, bad = validate_points(points, max_points)
    o = np.asarray(origin, np.float64).reshape(-1)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise PointCloudError("origin must be 3 finite numbers")
    if heading is not None and not np.isfinite(heading):
        raise PointCloudError("heading must be finite")
    return PointBatch(pts, o, time.time() if stamp is None else float(stamp),
                      stats={"points_in": pts.shape[1] + bad, "nonfinite": bad},
                      heading=None if heading is None else float(heading))


def crop_roi(batch: PointBatch, center_xy: tuple[float, float] | None, radius: float,
             z_min: float, z_max: float, max_range: float | None = None, lateral: float | None = None,
             forward_offset: float = 0.0) -> PointBatch:
    """Keep points in the horizontal region of interest, with z in origin_z + [z_min, z_max] and within range.

    With the sensor's heading known (and `lateral` given) the region is an ellipse ahead of the sensor:
    centred `forward_offset` along the heading, semi-axes `radius` (forward) and `lateral`; otherwise a
    circle of `radius` around `center_xy` (default: the sensor origin)."""
    x, y, z = batch.xyz
    ox, oy, oz = batch.origin
    if batch.heading is not None and lateral and center_xy is None:
        ch, sh = np.cos(batch.heading), np.sin(batch.heading)
        ex, ey = x - (ox + forward_offset * ch), y - (oy + forward_offset * sh)
        u = (ex * ch + ey * sh) * (1.0 / radius)
        v = (ey * ch - ex * sh) * (1.0 / lateral)
        keep = u * u + v * v <= 1.0
    else:
        cx, cy = (ox, oy) if center_xy is None else center_xy
        ex, ey = x - cx, y - cy
        keep = ex * ex + ey * ey <= radius * radius
    dz = z - oz
    keep &= (dz >= z_min) & (dz <= z_max)
    if max_range is not None:
        rx, ry = x - ox, y - oy
        keep &= rx * rx + ry * ry + dz * dz <= max_range * max_range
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
    r, c, inside = m.cell_index(batch.xyz[0], batch.xyz[1])
    if not inside.all():
        batch.stats["outside_map"] = batch.stats.get("outside_map", 0) + int(inside.size - np.count_nonzero(inside))
        batch = batch.select(inside)
        r, c = r[inside], c[inside]
        if len(batch) == 0:
            return batch
    p = batch.xyz
    z0 = p[2].min()
    iz = ((p[2] - z0) * (1.0 / leaf_z)).astype(np.int64)
    nz = int(iz.max()) + 1
    key = (r * m.shape[1] + c).astype(np.int64) * nz + iz
    order = np.argsort(key)
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    pg = np.take(p, order, axis=1)
    if batch.weights is None:
        sw = np.diff(np.r_[starts, len(ks)]).astype(np.float64)
    else:
        w = batch.weights[order]
        sw = np.add.reduceat(w, starts)
        pg *= w
    cent = np.add.reduceat(pg, starts, axis=1) / sw
    out = PointBatch(cent, batch.origin, batch.stamp, sw, (ks[starts] // nz), batch.stats)
    out.stats["voxels"] = len(out)
    return out


def remove_outliers(batch: PointBatch, cell_size: float = 0.06, min_neighbors: float = 3.0,
                    max_cells: int = 4_000_000) -> PointBatch:
    """Drop isolated points: fewer than `min_neighbors` other points in the surrounding 3x3x3 coarse cells."""
    n = len(batch)
    if n == 0:
        return batch
    p = batch.xyz
    lo = p.min(axis=1, keepdims=True)
    idx = ((p - lo) * (1.0 / cell_size)).astype(np.int64)
    dims = idx.max(axis=1) + 3
    if int(np.prod(dims)) > max_cells:
        cell_size *= float(np.cbrt(np.prod(dims) / max_cells)) * 1.05
        idx = ((p - lo) * (1.0 / cell_size)).astype(np.int64)
        dims = idx.max(axis=1) + 3
    idx += 1
    lin = (idx[2] * dims[1] + idx[1]) * dims[0] + idx[0]
    w = batch.weight_array()
    occ = np.bincount(lin, weights=w, minlength=int(np.prod(dims))).astype(np.float32)
    occ = occ.reshape(dims[2], dims[1], dims[0])
    total = ndimage.uniform_filter(occ, size=3, mode="constant") * 27.0
    neighbors = total.reshape(-1)[lin] - w
    keep = neighbors >= min_neighbors - 1e-3
    out = batch.select(keep)
    out.stats["outliers"] = out.stats.get("outliers", 0) + int(n - len(out))
    return out


@dataclass
class FusionState:
    """Per-cell bookkeeping of the fusion that is not part of the map: consecutive contradicting scans."""

    map_id: str = ""
    misses: np.ndarray | None = None

    def for_map(self, m: ElevationMap) -> np.ndarray:
        if self.map_id != m.map_id or self.misses is None or self.misses.shape != m.shape:
            self.map_id = m.map_id
            self.misses = np.zeros(m.shape, np.uint8)
        return self.misses


def fuse_top_surface(m: ElevationMap, batch: PointBatch, state: FusionState | None = None, band: float = 0.05,
                     sensor_sigma: float = 0.01, gate_sigma: float = 3.0, gate_abs: float = 0.03,
                     min_variance: float = 4e-6, clear_after: int = 3, min_weight: float = 1.0) -> FusionResult:
    """Fuse points into the top supporting surface per cell: mean of the points within `band` of the cell's top.

    A higher surface replaces the cell at once, a consistent one is averaged in by inverse variance, a lower
    one only after `clear_after` consecutive contradicting scans (so a partial view never erodes a block top).
    """
    state = state or FusionState()
    if batch.cells is None:
        batch = crop_to_map(batch, m)
    if len(batch) == 0:
        return FusionResult(version=m.version)
    p = batch.xyz
    w = batch.weight_array()
    if batch.cells is not None:
        cells = batch.cells
        z = p[2]
    else:
        cells = _cells_of(m, p)
        order = np.lexsort((p[2], cells))
        cells, z, w = cells[order], p[2][order], w[order]
    starts = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
    ends = np.r_[starts[1:], len(cells)] - 1
    top = z[ends]
    group = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(cells)]))
    wb = np.where(z >= top[group] - band, w, 0.0)
    sw = np.add.reduceat(wb, starts)
    swz = np.add.reduceat(wb * z, starts)
    swzz = np.add.reduceat(wb * z * z, starts)
    ok = sw >= min_weight
    ids = cells[starts][ok]
    sw, swz, swzz = sw[ok], swz[ok], swzz[ok]
    zm = swz / sw
    spread = np.maximum(swzz / sw - zm * zm, 0.0)
    vm = (sensor_sigma ** 2 + spread) / sw + min_variance
    rows, cols = np.divmod(ids, m.shape[1])
    vf = m.variance.reshape(-1)
    misses = state.for_map(m).reshape(-1)
    h0 = m.height[rows, cols].astype(np.float64)
    v0 = vf[ids].astype(np.float64)
    unknown = ~np.isfinite(h0)
    v0 = np.where(unknown | ~np.isfinite(v0), 1.0, v0)
    gate = gate_sigma * np.sqrt(v0 + vm) + gate_abs
    higher = unknown | (zm > h0 + gate)
    lower = ~unknown & (zm < h0 - gate)
    consistent = ~higher & ~lower
    miss = np.where(lower, misses[ids].astype(np.int64) + 1, 0)
    replace = higher | (lower & (miss >= clear_after))
    fused_v = 1.0 / (1.0 / v0 + 1.0 / vm)
    fused_h = (h0 / v0 + zm / vm) * fused_v
    new_h = np.where(replace, zm, np.where(consistent, fused_h, h0))
    new_v = np.maximum(np.where(replace, vm, np.where(consistent, fused_v, v0)), min_variance)
    misses[ids] = np.where(replace, 0, np.minimum(miss, 255)).astype(np.uint8)
    changed = replace | consistent
    cid = ids[changed]
    if cid.size == 0:
        return FusionResult(version=m.version)
    rows, cols = rows[changed], cols[changed]
    m.height[rows, cols] = new_h[changed]
    vf[cid] = new_v[changed]
    m.stamp.reshape(-1)[cid] = batch.stamp
    version = m.mark_cells_changed(rows, cols)
    batch.stats["cells_updated"] = int(cid.size)
    return FusionResult(int(cid.size), (int(rows.min()), int(rows.max()) + 1), (int(cols.min()), int(cols.max()) + 1),
                        version)


def _sum_rows(a: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted sum over rows i-k..i+k (zero outside) by shifted adds of whole rows: fast on C-ordered arrays."""
    k = len(weights) // 2
    out = a * weights[k] if weights[k] != 0 else np.zeros_like(a)
    n = a.shape[0]
    tmp = np.empty_like(a)
    for j in range(1, min(k, n - 1) + 1):
        for w, dst, src in ((weights[k + j], out[:-j], a[j:]), (weights[k - j], out[j:], a[:-j])):
            if w == 1:
                dst += src
            elif w == -1:
                dst -= src
            elif w != 0:
                t = tmp[:n - j]
                np.multiply(src, w, out=t)
                dst += t
    return out


def _window_basis(k: int, res: float) -> tuple[np.ndarray, np.ndarray]:
    """(dy, dx) cell offsets of a (2k+1)^2 window and its moment basis [1, x, y, xx, xy, yy] in metres."""
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    x, y = (dx.ravel() * res).astype(np.float32), (dy.ravel() * res).astype(np.float32)
    return np.stack([dy.ravel(), dx.ravel()]), np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def _window_fit(window: np.ndarray, mask: np.ndarray, basis: np.ndarray, res: float, min_cells: int):
    """Least-squares slopes (a, b) and validity of planes fitted to the masked cells of each window row
    (M, (2k+1)^2), with one matrix product per moment family."""
    zm = np.where(mask, window, np.float32(0.0))
    s6 = mask.astype(np.float32) @ basis
    s3 = zm @ basis[:, :3]
    n = s6[:, 0]
    inv = 1.0 / np.maximum(n, 1.0)
    mx, my, mz = s6[:, 1] * inv, s6[:, 2] * inv, s3[:, 0] * inv
    cxx = s6[:, 3] * inv - mx * mx
    cxy = s6[:, 4] * inv - mx * my
    cyy = s6[:, 5] * inv - my * my
    cxz = s3[:, 1] * inv - mx * mz
    cyz = s3[:, 2] * inv - my * mz
    det = cxx * cyy - cxy * cxy
    ok = (n >= min_cells) & (det > (0.25 * res * res) ** 2)
    inv_det = np.where(ok, 1.0 / np.maximum(det, 1e-30), 0.0)
    return (cyy * cxz - cxy * cyz) * inv_det, (cxx * cyz - cxy * cxz) * inv_det, ok


def _gather_windows(zn: np.ndarray, rows: np.ndarray, cols: np.ndarray, k: int, res: float):
    """(windows (M, (2k+1)^2), centre heights, basis) of zn around the given cells (NaN outside zn)."""
    zp = np.pad(zn, k, constant_values=np.nan)
    wp = zp.shape[1]
    (dy, dx), basis = _window_basis(k, res)
    base = (rows + k) * wp + (cols + k)
    flat = zp.ravel()
    return flat[base[:, None] + (dy * wp + dx)[None, :]], flat[base], basis


def _band_refit(window: np.ndarray, centre: np.ndarray, basis: np.ndarray, res: float, band: float,
                min_cells: int):
    """Slopes fitted only to the window cells within `band` of the centre cell's height (step edges)."""
    with np.errstate(invalid="ignore"):
        mask = np.abs(window - centre[:, None]) <= band
    return _window_fit(window, mask, basis, res, min_cells)


def estimate_normals(m: ElevationMap, rows: tuple[int, int], cols: tuple[int, int], radius: float = 0.07,
                     min_cells: int = 6, edge_band: float = 0.04, edge_rms: float = 0.01) -> None:
    """Plane-fit normals (least squares over the known cells within a (2k+1)^2 window, k = radius / cell)
    for the cells whose window touches rows x cols, as separable window sums of the height moments.

    Where the fit leaves more than `edge_rms` of residual (a step edge in the window), the cell is refitted
    using only the cells within `edge_band` of its own height, so a block top keeps a vertical normal up to
    its edge instead of leaning towards the ground. Large regions are split into two row bands computed on
    two threads (numpy releases the GIL), each writing its own rows."""
    k = max(1, int(round(radius / m.resolution)))
    h, w = m.shape
    r0, r1 = max(rows[0] - k, 0), min(rows[1] + k, h)
    c0, c1 = max(cols[0] - k, 0), min(cols[1] + k, w)
    if r1 <= r0 or c1 <= c0:
        return
    args = (k, min_cells, edge_band, edge_rms)
    if r1 - r0 < 64:
        _normals_block(m, r0, r1, c0, c1, *args)
        return
    mid = (r0 + r1) // 2
    for f in [_pool().submit(_normals_block, m, a, b, c0, c1, *args) for a, b in ((r0, mid), (mid, r1))]:
        f.result()


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=2, thread_name_prefix="terrain-normals")
    return _POOL


def _normals_block(m: ElevationMap, r0: int, r1: int, c0: int, c1: int, k: int, min_cells: int,
                   edge_band: float, edge_rms: float) -> None:
    """Normals of exactly the cells [r0, r1) x [c0, c1) (see estimate_normals)."""
    h, w = m.shape
    e0, e1 = max(r0 - k, 0), min(r1 + k, h)
    f0, f1 = max(c0 - k, 0), min(c1 + k, w)
    zr = m.height[e0:e1, f0:f1]
    known = np.isfinite(zr)
    if not known.any():
        return
    kn = known.astype(np.float32)
    ref = zr.flat[int(np.argmax(known))]  # any known height: centring keeps float32 sums precise
    z = np.where(known, zr - ref, np.float32(0.0))
    d = (np.arange(-k, k + 1) * m.resolution).astype(np.float32)
    one = np.ones(2 * k + 1, np.float32)
    d2 = d * d
    knt, zt = np.ascontiguousarray(kn.T), np.ascontiguousarray(z.T)
    k1, kd, kdd = (np.ascontiguousarray(_sum_rows(knt, v).T) for v in (one, d, d2))
    z1, zd = (np.ascontiguousarray(_sum_rows(zt, v).T) for v in (one, d))
    ysum = _sum_rows  # the y passes run over the whole extended block: contiguous arrays are twice as fast
    n = ysum(k1, one)
    sx, sy = ysum(kd, one), ysum(k1, d)
    sxx, syy, sxy = ysum(kdd, one), ysum(k1, d2), ysum(kd, d)
    sz, sxz, syz = ysum(z1, one), ysum(zd, one), ysum(z1, d)
    inv = np.float32(1.0) / np.maximum(n, np.float32(1.0))
    mx, my, mz = sx * inv, sy * inv, sz * inv
    cxx = sxx * inv - mx * mx
    cxy = sxy * inv - mx * my
    cyy = syy * inv - my * my
    cxz = sxz * inv - mx * mz
    cyz = syz * inv - my * mz
    det = cxx * cyy - cxy * cxy
    res2 = m.resolution * m.resolution
    ok = (n >= min_cells) & (det > np.float32((0.25 * res2) ** 2))
    inv_det = np.where(ok, np.float32(1.0) / np.maximum(det, np.float32(1e-30)), np.float32(0.0))
    a = (cyy * cxz - cxy * cyz) * inv_det
    b = (cxx * cyz - cxy * cxz) * inv_det
    sl = (slice(r0 - e0, r1 - e0), slice(c0 - f0, c1 - f0))
    if edge_band > 0:
        szz = ysum(np.ascontiguousarray(_sum_rows(np.ascontiguousarray((z * z).T), one).T), one)
        resid = (szz * inv - mz * mz) - a * cxz - b * cyz
        core = np.zeros_like(known)
        core[sl] = True
        flagged = np.flatnonzero((core & known & (n >= min_cells) & (resid > np.float32(edge_rms ** 2))).ravel())
        if flagged.size:
            fr, fc = np.divmod(flagged, f1 - f0)
            window, centre, basis = _gather_windows(zr - ref, fr, fc, k, m.resolution)
            ea, eb, eok = _band_refit(window, centre, basis, m.resolution, edge_band, min_cells)
            np.put(a, flagged[eok], ea[eok])
            np.put(b, flagged[eok], eb[eok])
    a, b, here = a[sl], b[sl], known[sl]
    inv_norm = 1.0 / np.sqrt(a * a + b * b + 1.0)
    out = m.normal[r0:r1, c0:c1]
    nan = np.float32(np.nan)
    out[..., 0] = np.where(here, -a * inv_norm, nan)
    out[..., 1] = np.where(here, -b * inv_norm, nan)
    out[..., 2] = np.where(here, inv_norm, nan)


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
                heading: float | None = None) -> ScanReport:
        """Fuse one scan (world points, sensor origin, optional sensor yaw) into `m`; raises PointCloudError
        (map unchanged) on unusable input."""
        t0 = time.perf_counter()
        batch = make_batch(points, origin, stamp, self.max_points, heading)
        for f in self.filters:
            if len(batch) == 0:
                break
            batch = f.filter(batch, m)
        batch.stats["points_kept"] = int(batch.weight_array().sum()) if len(batch) else 0
        result = self.fusion.fuse(m, batch) if len(batch) else FusionResult(version=m.version)
        for u in self.updaters:
            u.update(m, result)
        return ScanReport(dict(batch.stats), result, (time.perf_counter() - t0) * 1000.0)
