"""The shared 2.5D terrain model: a float elevation grid with normals, variance and stamps, batch lookups and tiles.

The terrain service fills it; the planner reads it (directly or through a replica). Row index = y, column
index = x; cell [r, c] covers x in origin[0] + [c, c+1) * resolution and y in origin[1] + [r, r+1) * resolution.
"""
from __future__ import annotations

import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.terrain.foot_placement import FootPlacement, _sole_offsets
from common.terrain.polygon import points_in_polygon

DEFAULT_TILE_SIZE = 64
_LAYERS = ("height", "normal", "variance", "stamp")
_DTYPES = {"height": np.float32, "normal": np.float32, "variance": np.float32, "stamp": np.float64}


def _new_map_id() -> str:
    return uuid.uuid4().hex[:16]


_UP = np.array([0.0, 0.0, 1.0])


def _as_xy2(xy: Any) -> np.ndarray:
    """(2, N) float64 x and y rows of positions given as (N, 2) or (N, 3)."""
    a = np.asarray(xy, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] < 2:
        raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {a.shape}")
    return a[:, :2].T


@dataclass(eq=False)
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
    cell_version: np.ndarray | None = None  # (H, W) int32: the map version that last changed each cell
    rolling: bool = False  # a window that follows the robot (its service says so): what lies outside may come in
    memory: Any = field(default=None, repr=False, compare=False)  # a GroundMemory of the cells moves dropped

    def __post_init__(self) -> None:
        self.resolution = float(self.resolution)
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        h, w = self.height.shape
        if self.normal.shape != (h, w, 3) or self.variance.shape != (h, w) or self.stamp.shape != (h, w):
            raise ValueError("layer shapes do not match the height grid")
        if self.tile_versions is None:
            self.tile_versions = np.zeros(self.tile_grid_shape, dtype=np.int64)
        if self.cell_version is None:
            ts = self.tile_size
            tv = np.repeat(np.repeat(self.tile_versions, ts, axis=0), ts, axis=1)[:h, :w]
            self.cell_version = np.where(np.isfinite(self.height), tv, 0).astype(np.int32)
        elif self.cell_version.shape != (h, w):
            raise ValueError("cell_version shape does not match the height grid")
        self._attach_padding()

    @classmethod
    def empty(cls, resolution: float, x_range: tuple[float, float], y_range: tuple[float, float],
              tile_size: int = DEFAULT_TILE_SIZE) -> ElevationMap:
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

    def copy(self) -> ElevationMap:
        """A deep copy (same map_id and version)."""
        return ElevationMap(self.resolution, self.origin, self.height.copy(), self.normal.copy(),
                            self.variance.copy(), self.stamp.copy(), self.version, self.tile_size,
                            self.map_id, self.tile_versions.copy(), self.cell_version.copy(), self.rolling,
                            None if self.memory is None else self.memory.copy())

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

    def _padded(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat views of the NaN-bordered height and normal buffers (re-attached if a layer was reassigned)."""
        if self.height.base is not self._hpad or self.normal.base is not self._npad:
            self._attach_padding()
        return self._hflat, self._nflat

    def _attach_padding(self) -> None:
        """Keep height/normal as views into buffers with a one-cell NaN border, so lookups never bounds-check."""
        h, w = self.height.shape
        hp = np.full((h + 2, w + 2), np.nan, np.float32)
        hp[1:-1, 1:-1] = self.height
        npad = np.full((h + 2, w + 2, 3), np.nan, np.float32)
        npad[1:-1, 1:-1] = self.normal
        self._hpad, self._npad = hp, npad
        self._hflat, self._nflat = hp.reshape(-1), npad.reshape(-1, 3)
        self.height, self.normal = hp[1:-1, 1:-1], npad[1:-1, 1:-1]
        self._place()

    def _place(self) -> None:
        """The lookups' offsets and bounds for the current origin and shape."""
        h, w = self.height.shape
        inv = 1.0 / self.resolution
        self._inv = inv
        self._off = np.array([[-self.origin[0] * inv], [-self.origin[1] * inv]])
        self._qmax = np.array([[w], [h]], np.uintp)
        self._off3, self._qmax3 = self._off[:, :, None], self._qmax[:, :, None]
        self._stride = w + 2
        self._corner_steps = np.array([[0], [1], [w + 2], [w + 3]], np.intp)

    def _grid(self, xy: np.ndarray) -> np.ndarray:
        """(2, ...) continuous cell coordinates (column, row) of world xy given as (2, ...)."""
        return xy * self._inv + (self._off if xy.ndim == 2 else self._off3)

    def _padded_index(self, f: np.ndarray) -> np.ndarray:
        """Padded flat index of integer-valued cell coordinates f (2, ...); anything outside lands on the border."""
        q = f.astype(np.intp).view(np.uintp)  # negatives wrap to huge values, so one minimum clips both sides
        np.minimum(q, self._qmax if f.ndim == 2 else self._qmax3, out=q)
        return (q[1] * self._stride + q[0]).view(np.intp)

    def _cells(self, g: np.ndarray) -> np.ndarray:
        """Padded flat index of the cell containing each grid coordinate (the NaN border outside the map)."""
        return self._padded_index(np.floor(g)) + (self._stride + 1)

    def _nearest_heights(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        hf, _ = self._padded()
        idx = self._cells(self._grid(np.array([np.asarray(x, np.float64), np.asarray(y, np.float64)])))
        return np.take(hf, idx).astype(np.float64)

    def _lookup(self, xy2: np.ndarray):
        """Heights at (2, N) points and what normals need: bilinear if all four cells are known, else the cell."""
        hf, _ = self._padded()
        g = self._grid(xy2)
        cell = self._cells(g)
        gb = g + 0.5
        fb = np.floor(gb)
        t = gb - fb
        corners = self._padded_index(fb) + self._corner_steps  # corner (0, 0) is at padded (row - 1 + 1, col - 1 + 1)
        tx, ty = t[0], t[1]
        ux, uy = 1.0 - tx, 1.0 - ty
        weights = np.array([ux * uy, tx * uy, ux * ty, tx * ty])
        bil = (np.take(hf, corners) * weights).sum(axis=0)
        use_bil = np.isfinite(bil)
        return np.where(use_bil, bil, np.take(hf, cell)), (corners, weights, use_bil, cell)

    def _normals(self, lookup) -> np.ndarray:
        corners, weights, use_bil, cell = lookup
        _, nf = self._padded()
        bil = (np.take(nf, corners, axis=0) * weights[:, :, None]).sum(axis=0)
        n = np.where((use_bil & np.isfinite(bil[:, 2]))[:, None], bil, np.take(nf, cell, axis=0))
        nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            return n * (1.0 / np.sqrt(nx * nx + ny * ny + nz * nz))[:, None]

    def heights_at(self, xy: Any) -> np.ndarray:
        """(N,) heights: bilinear where all 4 neighbouring cells are known, else the containing cell, else NaN."""
        return self._lookup(_as_xy2(xy))[0]

    def normals_at(self, xy: Any) -> np.ndarray:
        """(N, 3) unit normals (interpolated like heights_at, re-normalised), NaN where unknown."""
        return self._normals(self._lookup(_as_xy2(xy))[1])

    def known_at(self, xy: Any) -> np.ndarray:
        """(N,) True where the cell containing the point has a height."""
        hf, _ = self._padded()
        return np.isfinite(np.take(hf, self._cells(self._grid(_as_xy2(xy)))))

    def align_feet(self, x: Any, y: Any, yaw: Any, foot_size: tuple[float, float] = (0.26, 0.14),
                   clearance: float = 0.02, max_intrusion: float = 0.01,
                   samples: tuple[int, int] = (6, 4), offsets: np.ndarray | None = None) -> FootPlacement:
        """Place N soles on the terrain: z (bilinear) and roll/pitch from the centre cell's normal at the given yaw,
        then sample the tilted sole on a grid (or at ``offsets``, (K, 2) sole-frame u, v): terrain more than
        max_intrusion above a sample is an intrusion, within clearance below it a contact; unknown cells count as
        unsupported and are reported separately."""
        from common.terrain.align_kernel import align_soles
        xs = np.ascontiguousarray(np.asarray(x, np.float64).reshape(-1))
        ys = np.ascontiguousarray(np.asarray(y, np.float64).reshape(-1))
        yaws = np.ascontiguousarray(np.broadcast_to(np.asarray(yaw, np.float64).reshape(-1), xs.shape))
        hf, nf = self._padded()
        h, w = self.shape
        uv = _sole_offsets(float(foot_size[0]), float(foot_size[1]), int(samples[0]), int(samples[1])) \
            if offsets is None else np.ascontiguousarray(offsets, np.float64)
        z, roll, pitch, n, support, intrusion, unknown, valid = align_soles(
            hf, nf, self._inv, float(self._off[0, 0]), float(self._off[1, 0]), w, h, self._stride, xs, ys, yaws, uv,
            float(clearance), float(max_intrusion))
        return FootPlacement(z=z, roll=roll, pitch=pitch, normal=n, support=support, max_intrusion=intrusion,
                             unknown_fraction=unknown, valid_center=valid)

    def sole_buffers(self) -> tuple[np.ndarray, np.ndarray, float, float, float, int, int, int]:
        """What ``align_kernel.align_soles`` reads of this map: (flat padded heights, normals, 1 / resolution,
        column and row offsets, width, height, row stride), for compiled callers that place soles themselves."""
        hf, nf = self._padded()
        h, w = self.shape
        return hf, nf, float(self._inv), float(self._off[0, 0]), float(self._off[1, 0]), w, h, int(self._stride)

    def align_feet_reference(self, x: Any, y: Any, yaw: Any, foot_size: tuple[float, float] = (0.26, 0.14),
                             clearance: float = 0.02, max_intrusion: float = 0.01,
                             samples: tuple[int, int] = (6, 4)) -> FootPlacement:
        """``align_feet`` in vectorised numpy: the specification the compiled kernel is tested against."""
        xy = np.array([x, y], np.float64).reshape(2, -1)
        yaw = np.asarray(yaw, np.float64)
        z, (_, _, _, cell) = self._lookup(xy)
        hf, nf = self._padded()
        n = np.take(nf, cell, axis=0).astype(np.float64)
        nn = np.where(np.isfinite(n[:, 2:3]), n, _UP)
        nx, ny, nz = nn[:, 0], nn[:, 1], nn[:, 2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        lx = cy * nx + sy * ny  # the normal in the yawed frame
        ly = cy * ny - sy * nx
        cr = np.sqrt(lx * lx + nz * nz)  # cos(roll)
        pitch = np.arctan2(lx, nz)
        roll = np.arctan2(-ly, cr)
        icr = 1.0 / cr
        # sole axes in the world, R e_x and R e_y with R = Rz(yaw) Ry(pitch) Rx(roll), written with the normal
        a = nz * icr
        q = lx * ly * icr
        axes = np.array([[cy * a, sy * a, -lx * icr], [-cy * q - sy * cr, -sy * q + cy * cr, -nz * ly * icr]])
        uv = _sole_offsets(float(foot_size[0]), float(foot_size[1]), int(samples[0]), int(samples[1]))
        count = uv.shape[0]
        pts = (uv @ axes.reshape(2, -1)).reshape(count, 3, -1) + np.array([xy[0], xy[1], z])  # (S, 3, N)
        terrain = np.take(hf, self._cells(self._grid(pts[:, :2].transpose(1, 0, 2))))
        diff = terrain - pts[:, 2]  # NaN where the sample or the centre is unknown
        contact = (diff >= -clearance) & (diff <= max_intrusion)
        inv_count = 1.0 / count
        return FootPlacement(z=z, roll=roll, pitch=pitch, normal=n, support=contact.sum(axis=0) * inv_count,
                             max_intrusion=np.fmax.reduce(diff, axis=0),
                             unknown_fraction=np.isnan(diff).sum(axis=0) * inv_count, valid_center=np.isfinite(z))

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

    def move(self, origin: tuple[float, float], stamp: float = 0.0) -> bool:
        """Move the window to ``origin``, a whole number of tiles away, as grid_map's ``move()``
        (common.terrain.map_window.move_map); False when already there."""
        from common.terrain.map_window import move_map
        self._padded()
        moved = move_map(self, origin, stamp)
        self._place()
        return moved

    def mark_changed(self, rows: tuple[int, int], cols: tuple[int, int]) -> int:
        """Bump the version and stamp the tiles overlapping cell rows [r0, r1) x cols [c0, c1); returns it."""
        self.version += 1
        ts = self.tile_size
        r0, r1 = max(rows[0], 0), min(rows[1], self.shape[0])
        c0, c1 = max(cols[0], 0), min(cols[1], self.shape[1])
        if r1 > r0 and c1 > c0:
            self.tile_versions[r0 // ts:(r1 - 1) // ts + 1, c0 // ts:(c1 - 1) // ts + 1] = self.version
            self.cell_version[r0:r1, c0:c1] = self.version
        return self.version

    def mark_cells_changed(self, rows: np.ndarray, cols: np.ndarray) -> int:
        """Bump the version and stamp only the tiles that contain the given cells; returns the new version."""
        self.version += 1
        ts = self.tile_size
        self.tile_versions[np.asarray(rows) // ts, np.asarray(cols) // ts] = self.version
        self.cell_version[rows, cols] = self.version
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

    def tile_update(self, since_version: int = 0, tiles: Iterable[tuple[int, int]] | None = None,
                    compress: bool = True) -> dict:
        """An update with the cells changed after since_version (since 0: a snapshot of every known cell), in
        the compact format of common.terrain.update_codec."""
        from common.terrain.update_codec import encode_tiles
        keys = self.changed_tiles(since_version) if tiles is None else list(tiles)
        msg = self.geometry()
        msg.update({"version": int(self.version), "base_version": int(since_version), "full": since_version == 0})
        msg.update(encode_tiles(self, keys, since_version, compress))
        return msg

    def apply_tiles(self, update: dict) -> int:
        """Write an update's changed cells into this map (geometry must match); returns the new version.

        The update is decoded and checked whole before any cell is written, so a bad one changes nothing."""
        from common.terrain.update_codec import decode
        self._check_geometry(update)
        d = decode(update) if update.get("tiles") else None
        self.move(tuple(update["origin"]), float(update.get("stamp", 0.0)))
        if d is not None:
            r, c = d["rows"], d["cols"]
            self._padded()
            padded = (r + 1) * self._stride + (c + 1)  # flat writes into the NaN-bordered buffers: fastest
            self._hflat[padded] = d["height"]
            self._nflat[padded] = d["normal"]
            flat = r * self.shape[1] + c
            self.variance.reshape(-1)[flat] = d["variance"]
            self.stamp.reshape(-1)[flat] = d["stamp"]
            self.cell_version.reshape(-1)[flat] = int(update["version"])
            for row, col, v in d["tiles"]:
                self.tile_versions[row, col] = v
        self.version, self.rolling = int(update["version"]), bool(update.get("rolling", self.rolling))
        return self.version

    def _check_geometry(self, update: dict) -> None:
        """ValueError unless the update is of this grid, its origin here or whole tiles away (a moved window)."""
        from common.terrain.map_window import shift_cells
        if (abs(float(update["resolution"]) - self.resolution) > 1e-12
                or [int(v) for v in update["shape"]] != list(self.shape)
                or int(update.get("tile_size", self.tile_size)) != self.tile_size):
            raise ValueError("tile update geometry does not match the map")
        try:
            shift_cells(self.origin, tuple(update["origin"]), self.resolution, self.tile_size)
        except ValueError as e:
            raise ValueError(f"tile update geometry does not match the map: {e}") from None

    @classmethod
    def from_update(cls, update: dict) -> ElevationMap:
        """A map built from a full snapshot update (tiles not in it are unknown)."""
        h, w = (int(v) for v in update["shape"])
        res = float(update["resolution"])
        ox, oy = (float(v) for v in update["origin"])
        m = cls.empty(res, (ox, ox + w * res), (oy, oy + h * res), tile_size=int(update["tile_size"]))
        m.map_id = str(update["map_id"])
        m.apply_tiles(update)
        return m

    def to_dict(self) -> dict:
        """The whole map as a plain dict (arrays packed as {dtype, shape, data})."""
        from common.model.codec import pack_array
        d = self.geometry()
        d["version"] = int(self.version)
        for name in _LAYERS:
            d[name] = pack_array(np.ascontiguousarray(getattr(self, name)))
        d["tile_versions"] = pack_array(self.tile_versions)
        d["cell_version"] = pack_array(self.cell_version)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ElevationMap:
        """Inverse of to_dict; validates layer shapes and dtypes."""
        from common.model.codec import unpack_array
        layers = {}
        for name in _LAYERS:
            a = unpack_array(d[name]) if isinstance(d[name], dict) else np.asarray(d[name])
            layers[name] = np.array(a, dtype=_DTYPES[name])
        tv = d.get("tile_versions")
        tv = None if tv is None else np.array(unpack_array(tv) if isinstance(tv, dict) else tv, np.int64)
        cv = d.get("cell_version")
        cv = None if cv is None else np.array(unpack_array(cv) if isinstance(cv, dict) else cv, np.int32)
        m = cls(resolution=float(d["resolution"]), origin=tuple(d["origin"]), version=int(d.get("version", 0)),
                tile_size=int(d.get("tile_size", DEFAULT_TILE_SIZE)), map_id=str(d.get("map_id") or _new_map_id()),
                tile_versions=tv, cell_version=cv, **layers)
        if list(m.shape) != [int(v) for v in d.get("shape", m.shape)]:
            raise ValueError("map shape does not match its layers")
        if m.tile_versions.shape != m.tile_grid_shape:
            raise ValueError("tile_versions shape does not match the tile grid")
        return m
