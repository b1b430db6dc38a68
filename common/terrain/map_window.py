"""Moving a grid window over the world (grid_map's ``move()``): data stays fixed in the world frame, cells that
leave the window are dropped and the cells it newly covers are unknown.

The terrain map moves only in whole tiles, so its tile boundaries stay where they are in the world; the same
shift applies to every per-cell array kept beside the map (the fusion's and the normals' bookkeeping).
"""
from __future__ import annotations

from typing import Any

import numpy as np


def shift_cells(old: tuple[float, float], new: tuple[float, float], resolution: float,
                tile_size: int) -> tuple[int, int]:
    """(rows, cols) the origin moves by from ``old`` to ``new``; ValueError unless that is a whole number of
    tiles (a window that moves by less would cut its tiles, and its updates could not be replayed)."""
    cells = []
    for a, b in ((old[1], new[1]), (old[0], new[0])):
        d = (float(b) - float(a)) / resolution
        k = int(round(d))
        if abs(d - k) > 1e-6 or k % tile_size:
            raise ValueError(f"a move of the map by {d:.6g} cells is not a whole number of {tile_size}-cell tiles")
        cells.append(k)
    return cells[0], cells[1]


def shift_grid(a: np.ndarray, dr: int, dc: int, fill: Any) -> None:
    """Shift ``a`` (rows x cols [x ...]) in place for an origin moved by (dr, dc) cells: new ``a[r, c]`` is old
    ``a[r + dr, c + dc]`` (the same world cell); cells with no old counterpart get ``fill``."""
    h, w = a.shape[:2]
    if dr == 0 and dc == 0:
        return
    if abs(dr) >= h or abs(dc) >= w:
        a[...] = fill
        return
    dst = (slice(max(-dr, 0), h - max(dr, 0)), slice(max(-dc, 0), w - max(dc, 0)))
    src = (slice(max(dr, 0), h - max(-dr, 0)), slice(max(dc, 0), w - max(-dc, 0)))
    a[dst] = a[src]  # numpy copies through a buffer when the two overlap
    for band in uncovered(h, w, dr, dc):
        a[band] = fill


def uncovered(h: int, w: int, dr: int, dc: int) -> list[tuple[slice, slice]]:
    """The (row slice, col slice) bands of an (h, w) window that a move by (dr, dc) cells newly covers."""
    bands = []
    if dr > 0:
        bands.append((slice(max(h - dr, 0), h), slice(0, w)))
    elif dr < 0:
        bands.append((slice(0, min(-dr, h)), slice(0, w)))
    if dc > 0:
        bands.append((slice(0, h), slice(max(w - dc, 0), w)))
    elif dc < 0:
        bands.append((slice(0, h), slice(0, min(-dc, w))))
    return bands


def centred_origin(origin: tuple[float, float], shape: tuple[int, int], resolution: float, tile_size: int,
                   x: float, y: float) -> tuple[float, float]:
    """The origin, a whole number of tiles from ``origin``, whose window centre lies nearest (x, y) (on the world's
    tile grid, k * tile, when ``origin`` is: moves never add up rounding errors)."""
    tile = tile_size * resolution
    h, w = shape
    out = []
    for o, n, p in ((origin[0], w, x), (origin[1], h, y)):
        k = int(np.floor((p - (o + 0.5 * n * resolution)) / tile + 0.5))
        grid = o / tile
        on_grid = abs(grid - round(grid)) < 1e-9
        out.append(float(o) if not k else float((round(grid) + k) * tile) if on_grid else float(o + k * tile))
    return out[0], out[1]


def window_origin(size: tuple[float, float], resolution: float, tile_size: int, x: float,
                  y: float) -> tuple[tuple[float, float], tuple[int, int]]:
    """(origin on the world's tile grid, (rows, cols)) of a window of ``size`` metres centred near (x, y)."""
    w = max(1, int(np.ceil(float(size[0]) / resolution - 1e-9)))
    h = max(1, int(np.ceil(float(size[1]) / resolution - 1e-9)))
    tile = tile_size * resolution
    ox = int(np.floor((x - 0.5 * w * resolution) / tile + 0.5)) * tile
    oy = int(np.floor((y - 0.5 * h * resolution) / tile + 0.5)) * tile
    return (float(ox), float(oy)), (h, w)


def move_map(m: Any, origin: tuple[float, float], stamp: float = 0.0) -> bool:
    """Move an ElevationMap's window to ``origin`` in place: the data stays fixed in the world, cells that leave
    are dropped, newly covered cells are unknown (stamped ``stamp``) and carry the new version, so incremental
    updates since any older version carry them too; a map with a ``memory`` (common.terrain.ground_memory) folds the
cells that leave into it first. Bumps the version; False (nothing done) when already there."""
    dr, dc = shift_cells(m.origin, origin, m.resolution, m.tile_size)
    if dr == 0 and dc == 0:
        return False
    memory = getattr(m, "memory", None)
    if memory is not None:
        memory.remember(m, dr, dc)
    m.version += 1
    v, ts = m.version, m.tile_size
    for layer, fill in ((m.height, np.nan), (m.normal, np.nan), (m.variance, np.nan), (m.stamp, stamp),
                        (m.cell_version, v)):
        shift_grid(layer, dr, dc, fill)
    shift_grid(m.tile_versions, dr // ts, dc // ts, v)
    for rs, cs in uncovered(*m.shape, dr, dc):
        m.cell_version[rs, cs] = v
        m.tile_versions[rs.start // ts:(rs.stop - 1) // ts + 1, cs.start // ts:(cs.stop - 1) // ts + 1] = v
    m.origin = (float(origin[0]), float(origin[1]))
    return True
