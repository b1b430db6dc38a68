"""The shared 2.5D terrain model: a float elevation grid with normals, variance and stamps, batch lookups and tiles.

The terrain service fills it; the planner reads it (directly or through a replica). Row index = y, column
index = x; cell [r, c] covers x in origin[0] + [c, c+1) * resolution and y in origin[1] + [r, r+1) * resolution.
"""
from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

DEFAULT_TILE_SIZE = 64
_LAYERS = ("height", "normal", "variance", "stamp")
_DTYPES = {"height": np.float32, "normal": np.float32, "variance": np.float32, "stamp": np.float64}


@dataclass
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


def _new_map_id() -> str:
    return uuid.uuid4().hex[:16]


def _as_xy(xy: Any) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(xy, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] < 2:
        raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {a.shape}")
    return a[:, 0], a[:, 1]


@dataclass
class ElevationMap:
    """Top supporting surface per cell (float32, NaN = unknown) with unit normals (+z), variance and stamps."""

    resolution: float
    origin: tuple[float, float]
    height: np.ndarray
    normal: np.ndarray
    variance: np.ndarray
    stamp: np.ndarray
    version: int = 0
    tile_size: int = DEFAULT_TILE_SIZE
    map_id: str = field(default_factory=_new_map_id)
    tile_versions: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.resolution = float(self.resolution)
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        h, w = self.height.shape
        if self.normal.shape != (h, w, 3) or self.variance.shape != (h, w) or self.stamp.shape != (h, w):
            raise ValueError("layer shapes do not match the height grid")
        if self.tile_versions is None:
            self.tile_versions = np.zeros(self.tile_grid_shape, dtype=np.int64)

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, resolution: float, x_range: tuple[float, float], y_range: tuple[float, float],
              tile_size: int = DEFAULT_TILE_SIZE) -> "ElevationMap":
        """An all-unknown map covering x_range x y_range (metres) at the given cell size."""
        if resolution <= 0:
            raise ValueError("resolution must be > 0")
        w = max(1, int(np.ceil((x_range[1] - x_range[0]) / resolution - 1e-9)))
        h = max(1, int(np.ceil((y_range[1] - y_range[0]) / resolution - 1e-9)))
        return cls(resolution=resolution, origin=(x_range[0], y_range[0]),
                   height=np.full((h, w), np.nan, np.float32),
                   normal=np.full((h, w, 3), np.nan, np.float32),
                   variance=np.full((h, w), np.nan, np.float32),
                   stamp=np.zeros((h, w), np.float64), tile_size=tile_size)

    def copy(self) -> "ElevationMap":
        """A deep copy (same map_id and version)."""
        return ElevationMap(self.resolution, self.origin, self.height.copy(), self.normal.copy(),
                            self.variance.copy(), self.stamp.copy(), self.version, self.tile_size,
                            self.map_id, self.tile_versions.copy())

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    @property
    def x_range(self) -> tuple[float, float]:
        return self.origin[0], self.origin[0] + self.shape[1] * self.resolution

    @property
    def y_range(self) -> tuple[float, float]:
        return self.origin[1], self.origin[1] + self.shape[0] * self.resolution

    @property
    def tile_grid_shape(self) -> tuple[int, int]:
        h, w = self.shape
        return -(-h // self.tile_size), -(-w // self.tile_size)

    def known(self) -> np.ndarray:
        """(H, W) bool mask of cells with a height."""
        return np.isfinite(self.height)

    def cell_centers(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x, y of the centres of the given cells."""
        return (self.origin[0] + (np.asarray(cols) + 0.5) * self.resolution,
                self.origin[1] + (np.asarray(rows) + 0.5) * self.resolution)

    def cell_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, inside) of the cells containing world points."""
        inv = 1.0 / self.resolution
        c = np.floor((np.asarray(x, np.float64) - self.origin[0]) * inv).astype(np.intp)
        r = np.floor((np.asarray(y, np.float64) - self.origin[1]) * inv).astype(np.intp)
        h, w = self.shape
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        return r, c, inside

    # ------------------------------------------------------------------ batch lookups
    def _flat_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat cell index of each point, -1 outside the map."""
        r, c, inside = self.cell_index(x, y)
        return np.where(inside, r * self.shape[1] + c, -1)

    def _nearest_heights(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        idx = self._flat_index(x, y)
        h = np.take(self.height.reshape(-1), np.maximum(idx, 0)).astype(np.float64)
        h[idx < 0] = np.nan
        return h

    def _bilinear(self, x: np.ndarray, y: np.ndarray):
        """Corner flat indices, weights and the containing cell's flat index (-1 outside) for bilinear lookups."""
        h, w = self.shape
        inv = 1.0 / self.resolution
        fx = (x - self.origin[0]) * inv
        fy = (y - self.origin[1]) * inv
        cx = np.floor(fx).astype(np.intp)
        cy = np.floor(fy).astype(np.intp)
        inside = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
        cell = np.where(inside, cy * w + cx, -1)
        gx = fx - 0.5
        gy = fy - 0.5
        x0 = np.floor(gx).astype(np.intp)
        y0 = np.floor(gy).astype(np.intp)
        tx = gx - x0
        ty = gy - y0
        full = (x0 >= 0) & (x0 < w - 1) & (y0 >= 0) & (y0 < h - 1)
        x0 = np.clip(x0, 0, max(w - 2, 0))
        y0 = np.clip(y0, 0, max(h - 2, 0))
        i00 = y0 * w + x0
        x1 = min(1, w - 1)
        y1 = w if h > 1 else 0
        corners = (i00, i00 + x1, i00 + y1, i00 + y1 + x1)
        weights = ((1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty)
        return corners, weights, full, cell

    def heights_at(self, xy: Any) -> np.ndarray:
        """(N,) heights: bilinear where all 4 neighbouring cells are known, else the containing cell, else NaN."""
        x, y = _as_xy(xy)
        return self._heights(x, y)[0]

    def _heights(self, x: np.ndarray, y: np.ndarray):
        hf = self.height.reshape(-1)
        corners, weights, full, cell = self._bilinear(x, y)
        bil = (np.take(hf, corners[0]) * weights[0] + np.take(hf, corners[1]) * weights[1]
               + np.take(hf, corners[2]) * weights[2] + np.take(hf, corners[3]) * weights[3])
        near = np.take(hf, np.maximum(cell, 0)).astype(np.float64)
        near[cell < 0] = np.nan
        use_bil = full & np.isfinite(bil)
        return np.where(use_bil, bil, near), (corners, weights, use_bil, cell)

    def _normals(self, lookup) -> np.ndarray:
        corners, weights, use_bil, cell = lookup
        nf = self.normal.reshape(-1, 3)
        bil = (np.take(nf, corners[0], axis=0) * weights[0][:, None]
               + np.take(nf, corners[1], axis=0) * weights[1][:, None]
               + np.take(nf, corners[2], axis=0) * weights[2][:, None]
               + np.take(nf, corners[3], axis=0) * weights[3][:, None])
        near = np.take(nf, np.maximum(cell, 0), axis=0).astype(np.float64)
        near[cell < 0] = np.nan
        ok = use_bil & np.isfinite(bil[:, 2])
        n = np.where(ok[:, None], bil, near)
        norm = np.sqrt(np.einsum("ij,ij->i", n, n))
        with np.errstate(invalid="ignore", divide="ignore"):
            return n / norm[:, None]

    def normals_at(self, xy: Any) -> np.ndarray:
        """(N, 3) unit normals (interpolated like heights_at, re-normalised), NaN where unknown."""
        x, y = _as_xy(xy)
        return self._normals(self._heights(x, y)[1])

    def known_at(self, xy: Any) -> np.ndarray:
        """(N,) True where the cell containing the point has a height."""
        x, y = _as_xy(xy)
        return np.isfinite(self._nearest_heights(x, y))

    # ------------------------------------------------------------------ foot placement
    def align_feet(self, x: Any, y: Any, yaw: Any, foot_size: tuple[float, float] = (0.26, 0.14),
                   clearance: float = 0.02, max_intrusion: float = 0.01,
                   samples: tuple[int, int] = (6, 4)) -> FootPlacement:
        """Place N soles on the terrain: z and roll/pitch at the centre, then sample the tilted sole for contact."""
        x = np.atleast_1d(np.asarray(x, np.float64))
        y = np.atleast_1d(np.asarray(y, np.float64))
        yaw = np.broadcast_to(np.asarray(yaw, np.float64), x.shape)
        z, lookup = self._heights(x, y)
        n = self._normals(lookup)
        valid = np.isfinite(z) & np.isfinite(n[:, 2])
        cy, sy = np.cos(yaw), np.sin(yaw)
        nx = np.where(valid, n[:, 0], 0.0)
        ny = np.where(valid, n[:, 1], 0.0)
        nz = np.where(valid, n[:, 2], 1.0)
        # normal expressed in the yawed frame
        lx = cy * nx + sy * ny
        ly = -sy * nx + cy * ny
        pitch = np.arctan2(lx, nz)
        roll = np.arctan2(-ly, np.sqrt(lx * lx + nz * nz))
        u, v = _sole_offsets(float(foot_size[0]), float(foot_size[1]), int(samples[0]), int(samples[1]))
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        # R = Rz(yaw) Ry(pitch) Rx(roll) applied to (u, v, 0)
        r00 = cy * cp
        r01 = cy * sp * sr - sy * cr
        r10 = sy * cp
        r11 = sy * sp * sr + cy * cr
        r20 = -sp
        r21 = cp * sr
        zc = np.where(valid, z, 0.0)
        px = x[:, None] + r00[:, None] * u + r01[:, None] * v
        py = y[:, None] + r10[:, None] * u + r11[:, None] * v
        pz = zc[:, None] + r20[:, None] * u + r21[:, None] * v
        terrain = self._nearest_heights(px.reshape(-1), py.reshape(-1)).reshape(px.shape)
        diff = terrain - pz
        unknown = np.isnan(diff)
        with np.errstate(invalid="ignore"):
            contact = (diff >= -clearance) & (diff <= max_intrusion)
        count = u.size
        support = contact.sum(axis=1) / count
        unknown_fraction = unknown.sum(axis=1) / count
        worst = np.where(unknown, -np.inf, diff).max(axis=1)
        worst = np.where(np.isfinite(worst), worst, np.nan)
        support = np.where(valid, support, 0.0)
        unknown_fraction = np.where(valid, unknown_fraction, 1.0)
        worst = np.where(valid, worst, np.nan)
        zero = np.zeros_like(x)
        return FootPlacement(z=np.where(valid, z, np.nan), roll=np.where(valid, roll, zero),
                             pitch=np.where(valid, pitch, zero), normal=np.where(valid[:, None], n, np.nan),
                             support=support, max_intrusion=worst, unknown_fraction=unknown_fraction,
                             valid_center=valid)

    # ------------------------------------------------------------------ region queries
    def max_height_along_segment(self, p0: Any, p1: Any, width: float) -> np.ndarray:
        """(N,) highest known terrain in a band of the given width between two foot positions (NaN if none known)."""
        a = np.atleast_2d(np.asarray(p0, np.float64))[:, :2]
        b = np.atleast_2d(np.asarray(p1, np.float64))[:, :2]
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        res = self.resolution
        n_along = int(min(512, np.ceil(length.max(initial=0.0) / (0.5 * res)) + 1))
        n_across = int(min(64, max(1, np.ceil(width / (0.5 * res)) + 1)))
        t = np.linspace(0.0, 1.0, max(n_along, 2))
        s = np.linspace(-0.5 * width, 0.5 * width, n_across) if n_across > 1 else np.zeros(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(length > 0, d[:, 0] / length, 1.0)
            uy = np.where(length > 0, d[:, 1] / length, 0.0)
        px = a[:, 0, None, None] + d[:, 0, None, None] * t[None, :, None] - uy[:, None, None] * s[None, None, :]
        py = a[:, 1, None, None] + d[:, 1, None, None] * t[None, :, None] + ux[:, None, None] * s[None, None, :]
        h = self._nearest_heights(px.reshape(-1), py.reshape(-1)).reshape(len(a), -1)
        m = np.where(np.isnan(h), -np.inf, h).max(axis=1)
        return np.where(np.isfinite(m), m, np.nan)

    def height_range_in_polygon(self, polygon: Any) -> tuple[float, float, int]:
        """(min, max, known cell count) of the heights of cells whose centres lie in a polygon (M, 2)."""
        poly = np.asarray(polygon, np.float64)[:, :2]
        r0, c0, _ = self.cell_index(poly[:, 0].min(), poly[:, 1].min())
        r1, c1, _ = self.cell_index(poly[:, 0].max(), poly[:, 1].max())
        h, w = self.shape
        r0, r1 = max(int(r0), 0), min(int(r1), h - 1)
        c0, c1 = max(int(c0), 0), min(int(c1), w - 1)
        if r1 < r0 or c1 < c0:
            return float("nan"), float("nan"), 0
        rr, cc = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        px, py = self.cell_centers(rr.ravel(), cc.ravel())
        inside = points_in_polygon(px, py, poly)
        vals = self.height[r0:r1 + 1, c0:c1 + 1].ravel()[inside]
        vals = vals[np.isfinite(vals)]
        if vals.size == 0:
            return float("nan"), float("nan"), 0
        return float(vals.min()), float(vals.max()), int(vals.size)

    # ------------------------------------------------------------------ versioning and tiles
    def mark_changed(self, rows: tuple[int, int], cols: tuple[int, int]) -> int:
        """Bump the version and stamp the tiles overlapping cell rows [r0, r1) x cols [c0, c1); returns it."""
        self.version += 1
        ts = self.tile_size
        r0, r1 = max(rows[0], 0), min(rows[1], self.shape[0])
        c0, c1 = max(cols[0], 0), min(cols[1], self.shape[1])
        if r1 > r0 and c1 > c0:
            self.tile_versions[r0 // ts:(r1 - 1) // ts + 1, c0 // ts:(c1 - 1) // ts + 1] = self.version
        return self.version

    def mark_cells_changed(self, rows: np.ndarray, cols: np.ndarray) -> int:
        """Bump the version and stamp only the tiles that contain the given cells; returns the new version."""
        self.version += 1
        ts = self.tile_size
        self.tile_versions[np.asarray(rows) // ts, np.asarray(cols) // ts] = self.version
        return self.version

    def tile_slices(self, row: int, col: int) -> tuple[slice, slice]:
        ts = self.tile_size
        return slice(row * ts, min((row + 1) * ts, self.shape[0])), slice(col * ts, min((col + 1) * ts, self.shape[1]))

    def changed_tiles(self, since_version: int) -> list[tuple[int, int]]:
        """(row, col) of tiles changed after since_version."""
        rows, cols = np.nonzero(self.tile_versions > since_version)
        return list(zip(rows.tolist(), cols.tolist()))

    def geometry(self) -> dict:
        """The fields two maps must share for tiles to be exchanged."""
        return {"map_id": self.map_id, "resolution": self.resolution, "origin": list(self.origin),
                "shape": list(self.shape), "tile_size": self.tile_size}

    def tile_update(self, since_version: int = 0, tiles: Iterable[tuple[int, int]] | None = None) -> dict:
        """An update message with the tiles changed after since_version (since 0: a full snapshot)."""
        from common.codec import pack_array
        keys = self.changed_tiles(since_version) if tiles is None else list(tiles)
        out = []
        for row, col in keys:
            rs, cs = self.tile_slices(row, col)
            out.append({"row": int(row), "col": int(col), "version": int(self.tile_versions[row, col]),
                        **{name: pack_array(np.ascontiguousarray(getattr(self, name)[rs, cs]))
                           for name in _LAYERS}})
        msg = self.geometry()
        msg.update({"version": int(self.version), "base_version": int(since_version),
                    "full": since_version == 0, "tiles": out})
        return msg

    def apply_tiles(self, update: dict) -> int:
        """Write an update's tiles into this map (geometry must match); returns the new version."""
        from common.codec import unpack_array
        self._check_geometry(update)
        th, tw = self.tile_grid_shape
        for t in update.get("tiles", []):
            row, col = int(t["row"]), int(t["col"])
            if not (0 <= row < th and 0 <= col < tw):
                raise ValueError(f"tile ({row}, {col}) outside the {th}x{tw} tile grid")
            rs, cs = self.tile_slices(row, col)
            shape = (rs.stop - rs.start, cs.stop - cs.start)
            for name in _LAYERS:
                a = unpack_array(t[name]) if isinstance(t[name], dict) else np.asarray(t[name])
                want = shape + ((3,) if name == "normal" else ())
                if a.shape != want:
                    raise ValueError(f"tile ({row}, {col}) layer {name}: shape {a.shape}, expected {want}")
                getattr(self, name)[rs, cs] = a
            self.tile_versions[row, col] = int(t.get("version", update["version"]))
        self.version = int(update["version"])
        return self.version

    def _check_geometry(self, update: dict) -> None:
        if (abs(float(update["resolution"]) - self.resolution) > 1e-12
                or [int(v) for v in update["shape"]] != list(self.shape)
                or int(update.get("tile_size", self.tile_size)) != self.tile_size
                or any(abs(float(a) - b) > 1e-9 for a, b in zip(update["origin"], self.origin))):
            raise ValueError("tile update geometry does not match the map")

    @classmethod
    def from_update(cls, update: dict) -> "ElevationMap":
        """A map built from a full snapshot update (tiles not in it are unknown)."""
        h, w = (int(v) for v in update["shape"])
        res = float(update["resolution"])
        ox, oy = (float(v) for v in update["origin"])
        m = cls.empty(res, (ox, ox + w * res), (oy, oy + h * res), tile_size=int(update["tile_size"]))
        m.map_id = str(update["map_id"])
        m.apply_tiles(update)
        return m

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """The whole map as a plain dict (arrays packed as {dtype, shape, data})."""
        from common.codec import pack_array
        d = self.geometry()
        d["version"] = int(self.version)
        for name in _LAYERS:
            d[name] = pack_array(np.ascontiguousarray(getattr(self, name)))
        d["tile_versions"] = pack_array(self.tile_versions)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ElevationMap":
        """Inverse of to_dict; validates layer shapes and dtypes."""
        from common.codec import unpack_array
        layers = {}
        for name in _LAYERS:
            a = unpack_array(d[name]) if isinstance(d[name], dict) else np.asarray(d[name])
            layers[name] = np.array(a, dtype=_DTYPES[name])
        tv = d.get("tile_versions")
        tv = None if tv is None else np.array(unpack_array(tv) if isinstance(tv, dict) else tv, np.int64)
        m = cls(resolution=float(d["resolution"]), origin=tuple(d["origin"]), version=int(d.get("version", 0)),
                tile_size=int(d.get("tile_size", DEFAULT_TILE_SIZE)), map_id=str(d.get("map_id") or _new_map_id()),
                tile_versions=tv, **layers)
        if list(m.shape) != [int(v) for v in d.get("shape", m.shape)]:
            raise ValueError("map shape does not match its layers")
        if m.tile_versions.shape != m.tile_grid_shape:
            raise ValueError("tile_versions shape does not match the tile grid")
        return m


_OFFSET_CACHE: dict[tuple[float, float, int, int], tuple[np.ndarray, np.ndarray]] = {}


def _sole_offsets(length: float, width: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Sole-frame (u, v) sample offsets at the centres of an nx x ny grid over the sole, cached."""
    key = (length, width, nx, ny)
    hit = _OFFSET_CACHE.get(key)
    if hit is None:
        us = (np.arange(nx) + 0.5) / nx * length - 0.5 * length
        vs = (np.arange(ny) + 0.5) / ny * width - 0.5 * width
        uu, vv = np.meshgrid(us, vs, indexing="ij")
        hit = (uu.reshape(1, -1), vv.reshape(1, -1))
        if len(_OFFSET_CACHE) > 64:
            _OFFSET_CACHE.clear()
        _OFFSET_CACHE[key] = hit
    return hit


def points_in_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule test of points against a simple polygon (M, 2), vectorised over points."""
    x = np.asarray(x, np.float64)[:, None]
    y = np.asarray(y, np.float64)[:, None]
    xi, yi = poly[:, 0][None, :], poly[:, 1][None, :]
    xj, yj = np.roll(poly[:, 0], 1)[None, :], np.roll(poly[:, 1], 1)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = ((yi > y) != (yj > y)) & (x < (xj - xi) * (y - yi) / (yj - yi) + xi)
    return (np.count_nonzero(cross, axis=1) % 2) == 1
