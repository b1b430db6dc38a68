"""What the terrain service shows in Rerun: the height grid as one Mesh3D per tile, re-logged only when it changed.

Entities: ``world/terrain/tiles/r{row}_c{col}`` (Mesh3D coloured by height or slope, optionally with the map's
normals for shading, which cost a third more bytes; the tile's version and known fraction as AnyValues) and
``metrics/terrain/*`` (fusion timings and counts). Unknown cells leave holes: a mesh quad is drawn only when
every cell it spans is known.

A rolling map's window moves in whole tiles: entity paths count tiles in the world (from where the view first saw
the map), so a tile that stays in the window keeps its entity; tiles that leave are cleared, and the tiles at the
window's far edges are drawn again (their meshes reached into cells now gone).

The recording's growth is bounded: changed tiles wait in a dirty set and are logged at most every ``period``
seconds within a byte budget (a token bucket; tiles never drawn first, then the longest undrawn); a tile whose
mesh moved less than ``min_change`` and gained few known vertices since it was last drawn is not logged again.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.runtime.rerun_log import stamp
from common.terrain.map_window import shift_cells

ROOT = "world/terrain"
# anchors of a perceptual blue-green-yellow colour map (viridis-like), from low to high
_ANCHORS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], np.float64)


def colormap(t: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours for values in [0, 1] (clipped)."""
    t = np.clip(np.nan_to_num(np.asarray(t, np.float64), nan=0.0), 0.0, 1.0) * (len(_ANCHORS) - 1)
    i = np.minimum(t.astype(np.intp), len(_ANCHORS) - 2)
    f = (t - i)[:, None]
    return (_ANCHORS[i] * (1 - f) + _ANCHORS[i + 1] * f).round().astype(np.uint8)


@dataclass
class TileMesh:
    """One tile's mesh: vertices and normals (float32), triangles (uint32 indices), per-vertex colours (uint8)."""

    positions: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray
    heights: np.ndarray  # the sampled grid (NaN where no quad uses the vertex), to tell later whether it changed
    normals: np.ndarray | None = None

    @property
    def nbytes(self) -> int:
        n = 0 if self.normals is None else self.normals.nbytes
        return int(self.positions.nbytes + self.triangles.nbytes + self.colors.nbytes // 3 * 4 + n)


def _samples(start: int, stop: int, stride: int) -> np.ndarray:
    """Grid indices start, start+stride, ... and always the last one, ``stop``."""
    idx = np.arange(start, stop + 1, stride)
    return idx if idx[-1] == stop else np.append(idx, stop)


def tile_mesh(m: Any, row: int, col: int, stride: int = 1, color: str = "height",
              z_range: tuple[float, float] = (-0.25, 1.25), max_slope: float = np.radians(45.0),
              normals: bool = False) -> TileMesh:
    """The mesh of tile (row, col) of an ElevationMap: vertices at cell centres every ``stride`` cells.

    The tile reaches one cell into its right and upper neighbours so adjacent tiles meet without a gap.
    A quad (two triangles) is kept only when all cells inside it are known, so unknown cells are holes.
    """
    h, w = m.shape
    ts = m.tile_size
    r0, c0 = row * ts, col * ts
    r1, c1 = min(r0 + ts, h - 1), min(c0 + ts, w - 1)
    empty = TileMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), np.zeros((0, 3), np.uint8),
                     np.zeros((0, 0), np.float32))
    if r1 <= r0 or c1 <= c0:
        return empty
    block = np.asarray(m.height[r0:r1 + 1, c0:c1 + 1], np.float32)
    unknown = ~np.isfinite(block)
    # integral image of unknown cells: the count inside any cell rectangle in O(1)
    ii = np.zeros((block.shape[0] + 1, block.shape[1] + 1), np.int32)
    ii[1:, 1:] = np.cumsum(np.cumsum(unknown, 0, dtype=np.int32), 1, dtype=np.int32)
    vr = _samples(0, r1 - r0, stride)
    vc = _samples(0, c1 - c0, stride)
    a0, a1 = vr[:-1], vr[1:] + 1
    b0, b1 = vc[:-1], vc[1:] + 1
    holes = (ii[a1][:, b1] - ii[a0][:, b1] - ii[a1][:, b0] + ii[a0][:, b0])
    quads = holes == 0
    z = block[np.ix_(vr, vc)]
    if not quads.any():
        return TileMesh(empty.positions, empty.triangles, empty.colors, np.full(z.shape, np.nan, np.float32))
    nr, nc = len(vr), len(vc)
    vid = np.arange(nr * nc, dtype=np.int64).reshape(nr, nc)
    qi, qj = np.nonzero(quads)
    a, b = vid[qi, qj], vid[qi, qj + 1]
    c, d = vid[qi + 1, qj], vid[qi + 1, qj + 1]
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])
    used = np.zeros(nr * nc, bool)
    used[tris.ravel()] = True
    remap = np.cumsum(used) - 1
    keep = np.nonzero(used)[0]
    gi, gj = np.divmod(keep, nc)
    rows, cols = r0 + vr[gi], c0 + vc[gj]
    x, y = m.cell_centers(rows, cols)
    zz = z[gi, gj]
    positions = np.column_stack([x, y, zz]).astype(np.float32)
    if color == "slope":
        nz = np.clip(np.asarray(m.normal[rows, cols, 2], np.float64), -1.0, 1.0)
        t = np.arccos(np.nan_to_num(nz, nan=1.0)) / max_slope
    else:
        t = (zz - z_range[0]) / max(z_range[1] - z_range[0], 1e-6)
    drawn = np.full(nr * nc, np.nan, np.float32)
    drawn[keep] = zz
    n = None
    if normals:
        n = np.asarray(m.normal[rows, cols], np.float32)
        n = np.where(np.isfinite(n), n, np.float32([0, 0, 1]))
    return TileMesh(positions, remap[tris].astype(np.uint32), colormap(t), drawn.reshape(nr, nc), n)


def mesh_changed(old: np.ndarray | None, new: np.ndarray, min_change: float, min_new_fraction: float) -> bool:
    """Whether a tile's sampled grid differs enough from what was last drawn to be logged again."""
    if old is None or old.shape != new.shape:
        return True
    ko, kn = np.isfinite(old), np.isfinite(new)
    if np.count_nonzero(ko & ~kn) or np.count_nonzero(kn & ~ko) > min_new_fraction * new.size:
        return True
    both = ko & kn
    return bool(both.any() and np.max(np.abs(old[both] - new[both])) > min_change)


def _path(rc: tuple[int, int]) -> str:
    return f"{ROOT}/tiles/r{rc[0]}_c{rc[1]}"


class TerrainView:
    """Logs the terrain service's map and metrics to a RecordingStream; every method is a no-op without one."""

    def __init__(self, rec: Any | None, *, mesh_spacing: float = 0.04, color: str = "height",
                 z_range: tuple[float, float] = (-0.25, 1.25), period: float = 1.0, bytes_per_s: float = 40_000.0,
                 burst_bytes: float = 400_000.0, min_change: float = 0.02, min_new_fraction: float = 0.02,
                 normals: bool = False, clock: Callable[[], float] = time.monotonic):
        self.rec = rec
        self.normals = normals
        self.clock = clock
        self.mesh_spacing = mesh_spacing
        self.color = color
        self.z_range = z_range
        self.period = period
        self.rate = bytes_per_s
        self.burst = burst_bytes
        self.min_change = min_change
        self.min_new_fraction = min_new_fraction
        self._tokens = burst_bytes
        self._refill = clock()
        self._last_flush = 0.0
        self._map_key: tuple | None = None
        self._origin: tuple[float, float] | None = None
        self._offset = (0, 0)  # world tile of the window's tile (0, 0), counted from the first origin seen
        self._seen = 0
        self._dirty: dict[tuple[int, int], int] = {}
        self._pending_logged = -1
        self._drawn: dict[tuple[int, int], np.ndarray] = {}
        self._drawn_at: dict[tuple[int, int], float] = {}
        self.stats = {"tiles_logged": 0, "tiles_skipped_unchanged": 0, "bytes_logged": 0, "flushes": 0}

    @classmethod
    def from_params(cls, rec: Any | None, params: Any) -> TerrainView:
        """A view configured by the terrain parameters ``terrain/rerun/{color,z_range,mesh_spacing,bytes_per_s,
        normals}``."""
        color = str(params.get("terrain/rerun/color", "height"))
        if color not in ("height", "slope"):
            raise ValueError(f"terrain/rerun/color must be 'height' or 'slope', got {color!r}")
        z = params.get_floats("terrain/rerun/z_range", [-0.25, 1.25])
        spacing = params.get_float("terrain/rerun/mesh_spacing", 0.04)
        rate = params.get_float("terrain/rerun/bytes_per_s", 40_000.0)
        if len(z) != 2 or not z[0] < z[1] or spacing <= 0 or rate <= 0:
            raise ValueError("terrain/rerun: z_range must be [low, high] with low < high, mesh_spacing and "
                             "bytes_per_s positive")
        normals = params.get("terrain/rerun/normals", False)
        if not isinstance(normals, bool):
            raise ValueError(f"terrain/rerun/normals must be true or false, got {normals!r}")
        return cls(rec, mesh_spacing=spacing, color=color, z_range=(z[0], z[1]), bytes_per_s=rate, normals=normals)

    def scan(self, m: Any, lock: Any, report: Any, latency_ms: float, dropped_scans: int) -> None:
        """After a fused scan: the fusion metrics now, the changed tiles when the period and budget allow."""
        if self.rec is None:
            return
        import rerun as rr

        stamp(self.rec)
        self.rec.log("metrics/terrain/update_latency_ms", rr.Scalars(float(latency_ms)))
        self.rec.log("metrics/terrain/fuse_ms", rr.Scalars(float(report.duration_ms)))
        self.rec.log("metrics/terrain/points_in", rr.Scalars(float(report.points_in)))
        self.rec.log("metrics/terrain/points_kept", rr.Scalars(float(report.points_kept)))
        self.rec.log("metrics/terrain/dropped_scans", rr.Scalars(float(dropped_scans)))
        self.update(m, lock)

    def update(self, m: Any, lock: Any) -> int:
        """Note the tiles changed since the last call and log what the budget allows; returns tiles logged."""
        if self.rec is None:
            return 0
        with lock:
            key = (m.map_id, m.shape, m.resolution, m.tile_size)
            if key != self._map_key or not self._follow(m):
                self._reset(key, m.origin)
            r0, c0 = self._offset
            for r, c in m.changed_tiles(self._seen):
                self._dirty[(r + r0, c + c0)] = int(m.tile_versions[r, c])
                for rc in ((r - 1, c), (r, c - 1), (r - 1, c - 1)):  # they reach into this tile's first row/column
                    if (rc[0] + r0, rc[1] + c0) in self._drawn:
                        self._dirty.setdefault((rc[0] + r0, rc[1] + c0), int(m.tile_versions[rc]))
            self._seen = int(m.version)
        now = self.clock()
        if not self._dirty or now - self._last_flush < self.period:
            return 0
        self._last_flush = now
        self._tokens = min(self.burst, self._tokens + (now - self._refill) * self.rate)
        self._refill = now
        return self._flush(m, lock)

    def _follow(self, m: Any) -> bool:
        """Follow a move of the window (whole tiles): clear the tiles that left, redraw the far edges; False when
        the map is elsewhere in a way no move explains (the view starts over)."""
        import rerun as rr

        if m.origin == self._origin:
            return True
        try:
            dr, dc = shift_cells(self._origin, m.origin, m.resolution, m.tile_size)
        except ValueError:
            return False
        ts = m.tile_size
        self._origin = m.origin
        self._offset = r0, c0 = self._offset[0] + dr // ts, self._offset[1] + dc // ts
        th, tw = m.tile_grid_shape
        stamp(self.rec)
        for rc in list(self._drawn):
            r, c = rc[0] - r0, rc[1] - c0
            if 0 <= r < th and 0 <= c < tw:
                if r == th - 1 or c == tw - 1:
                    self._dirty.setdefault(rc, int(m.tile_versions[r, c]))
                continue
            self.rec.log(_path(rc), rr.Clear(recursive=False))
            del self._drawn[rc]
            self._drawn_at.pop(rc, None)
        for rc in [k for k in self._dirty if not (0 <= k[0] - r0 < th and 0 <= k[1] - c0 < tw)]:
            del self._dirty[rc]
        return True

    def _reset(self, key: tuple, origin: tuple[float, float]) -> None:
        import rerun as rr

        stamp(self.rec)
        for rc in self._drawn:
            self.rec.log(_path(rc), rr.Clear(recursive=False))
        self._map_key = key
        self._origin = origin
        self._offset = (0, 0)
        self._seen = 0
        self._dirty.clear()
        self._drawn.clear()
        self._drawn_at.clear()

    def _flush(self, m: Any, lock: Any) -> int:
        import rerun as rr

        stride = max(1, int(round(self.mesh_spacing / m.resolution)))
        logged = 0
        r0, c0 = self._offset
        for rc in sorted(self._dirty, key=lambda k: self._drawn_at.get(k, -1.0)):
            if self._tokens <= 0:
                break
            r, c = rc[0] - r0, rc[1] - c0
            with lock:
                inside = 0 <= r < m.tile_grid_shape[0] and 0 <= c < m.tile_grid_shape[1]
                if inside:
                    mesh = tile_mesh(m, r, c, stride, self.color, self.z_range, normals=self.normals)
                    version = int(m.tile_versions[r, c])
            del self._dirty[rc]
            if not inside:  # the map was replaced meanwhile: its next update starts the view over
                continue
            if not mesh_changed(self._drawn.get(rc), mesh.heights, self.min_change, self.min_new_fraction):
                self.stats["tiles_skipped_unchanged"] += 1
                continue
            self._drawn[rc] = mesh.heights
            self._drawn_at[rc] = self.clock()
            path = _path(rc)
            stamp(self.rec)
            if len(mesh.triangles) == 0:
                self.rec.log(path, rr.Clear(recursive=False))
                continue
            known = float(np.isfinite(mesh.heights).mean())
            self.rec.log(path, rr.Mesh3D(vertex_positions=mesh.positions, triangle_indices=mesh.triangles,
                                         vertex_colors=mesh.colors, vertex_normals=mesh.normals),
                         rr.AnyValues(tile_row=rc[0], tile_col=rc[1], tile_version=version, known_fraction=known))
            self._tokens -= mesh.nbytes
            self.stats["tiles_logged"] += 1
            self.stats["bytes_logged"] += mesh.nbytes
            logged += 1
        self.stats["flushes"] += 1
        if len(self._dirty) != self._pending_logged:
            self._pending_logged = len(self._dirty)
            self.rec.log("metrics/terrain/tiles_pending", rr.Scalars(float(self._pending_logged)))
        return logged
