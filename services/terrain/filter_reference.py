"""Plain numpy specifications of the compiled point filters in filter_kernels and voxel_kernels, which tests hold
them equal to."""
from __future__ import annotations

import numpy as np


def select_points(xyz: np.ndarray, weights: np.ndarray, has_weights: bool, cells: np.ndarray, has_cells: bool,
                  keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """filter_kernels.select_points: the points (and their weights and cells, when present) where `keep` holds."""
    return (xyz[:, keep], weights[keep] if has_weights else np.empty(0),
            cells[keep] if has_cells else np.empty(0, np.int64))


def roi_mask(xyz: np.ndarray, ox: float, oy: float, oz: float, use_ellipse: bool, ch: float, sh: float, fwd: float,
             radius: float, lateral: float, cx: float, cy: float, z_min: float, z_max: float, max_range: float,
             min_range: float) -> np.ndarray:
    """filter_kernels.roi_mask: inside the ellipse ahead of the sensor (or the circle), the z band and the range band."""
    x, y, z = xyz
    if use_ellipse:
        ex, ey = x - (ox + fwd * ch), y - (oy + fwd * sh)
        u = (ex * ch + ey * sh) * (1.0 / radius)
        v = (ey * ch - ex * sh) * (1.0 / lateral if lateral > 0 else 0.0)
        keep = u * u + v * v <= 1.0
    else:
        keep = (x - cx) ** 2 + (y - cy) ** 2 <= radius * radius
    dz = z - oz
    keep &= (dz >= z_min) & (dz <= z_max)
    if max_range > 0 or min_range > 0:
        d2 = (x - ox) ** 2 + (y - oy) ** 2 + dz * dz
        keep &= ((max_range <= 0) | (d2 <= max_range * max_range)) & (d2 >= min_range * min_range)
    return keep


def voxel_grid(xyz: np.ndarray, weights: np.ndarray, has_weights: bool, ox: float, oy: float, inv_res: float,
               h: int, w: int, leaf_z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """voxel_kernels.voxel_grid: the weighted centroid of each (map cell, leaf_z slice above the lowest point on the
    map) voxel, sorted by (cell, z), with the summed weights, the cells and how many points fell off the map."""
    c = np.floor((xyz[0] - ox) * inv_res)
    r = np.floor((xyz[1] - oy) * inv_res)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    outside = int(np.count_nonzero(~inside))
    if outside == xyz.shape[1]:
        return np.empty((3, 0)), np.empty(0), np.empty(0, np.int64), outside
    p = xyz[:, inside]
    wt = weights[inside] if has_weights else np.ones(p.shape[1])
    cell = (r[inside] * w + c[inside]).astype(np.int64)
    order = np.lexsort((p[2], cell))
    p, wt, cell = p[:, order], wt[order], cell[order]
    iz = np.floor((p[2] - p[2].min()) * (1.0 / leaf_z))
    start = np.flatnonzero(np.r_[True, (cell[1:] != cell[:-1]) | (iz[1:] != iz[:-1])])
    sw = np.add.reduceat(wt, start)
    return np.add.reduceat(p * wt, start, axis=1) / sw, sw, cell[start], outside


def grid_neighbors(xyz: np.ndarray, weights: np.ndarray, has_weights: bool, cell_size: float,
                   max_cells: int) -> np.ndarray:
    """filter_kernels.grid_neighbors: the weight of the other points in each point's 3x3x3 block of a dense grid of
    coarse cells over the points' bounding box, the cell grown until the grid has at most max_cells cells."""
    wt = weights if has_weights else np.ones(xyz.shape[1])
    lo, hi = xyz.min(axis=1), xyz.max(axis=1)
    cs = cell_size
    for _ in range(8):
        dims = np.floor((hi - lo) / cs).astype(np.int64) + 3
        total = int(np.prod(dims))
        if total <= max_cells:
            break
        cs *= (total / max_cells) ** (1.0 / 3.0) * 1.05
    idx = np.floor((xyz - lo[:, None]) * (1.0 / cs)).astype(np.int64) + 1
    occ = np.zeros(dims[::-1], np.float32)
    np.add.at(occ, (idx[2], idx[1], idx[0]), wt.astype(np.float32))
    acc = np.zeros(xyz.shape[1])
    for dz, dy, dx in np.ndindex(3, 3, 3):
        acc += occ[idx[2] + dz - 1, idx[1] + dy - 1, idx[0] + dx - 1]
    return acc - wt


def _groups(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first index, one past the last) of each run of equal cells in a cell-sorted batch."""
    start = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
    return start, np.r_[start[1:], len(cells)]


def wall_cells(z: np.ndarray, wts: np.ndarray, cells: np.ndarray, band: float, fraction: float,
               keep_above: float = np.inf) -> np.ndarray:
    """filter_kernels.wall_cells: False in each cell spanning more than 2 * band whose top band holds less than
    `fraction` of its weight, unless its top reaches `keep_above`."""
    if len(cells) == 0:
        return np.ones(0, np.bool_)
    start, end = _groups(cells)
    top = np.repeat(z[end - 1], end - start)
    near = np.add.reduceat(np.where(z >= top - band, wts, 0.0), start)
    wall = ((z[end - 1] - z[start] > 2.0 * band) & (near < fraction * np.add.reduceat(wts, start))
            & (z[end - 1] < keep_above))
    return ~np.repeat(wall, end - start)


def surface_support(z: np.ndarray, cells: np.ndarray, height: np.ndarray, radius: int, dz: float,
                    min_support: int) -> np.ndarray:
    """filter_kernels.surface_support: in each cell, the points above its highest supported one go; a point is
    supported by its own cell's mapped height within dz, or by `min_support` other cells within `radius` whose
    mapped height or any point of the batch lies within dz of it."""
    n = len(cells)
    if n == 0:
        return np.ones(0, np.bool_)
    h, w = height.shape
    rows, cols = cells // w, cells % w
    key = cells * n + np.unique(z, return_inverse=True)[1]  # (cell, z) order as one exact integer, sorted
    count = np.zeros(n, np.int64)
    for dr, dc in np.ndindex(2 * radius + 1, 2 * radius + 1):
        rr, cc = rows + dr - radius, cols + dc - radius
        on = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w) & ((rr != rows) | (cc != cols))
        hm = height[np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1)]
        hit = np.isfinite(hm) & (np.abs(hm - z) <= dz)
        other = rr * w + cc
        at = np.searchsorted(key, other * n + (key - cells * n))
        for j in (np.minimum(at, n - 1), np.maximum(at - 1, 0)):  # the batch's nearest z above and below, there
            hit |= (cells[j] == other) & (np.abs(z[j] - z) <= dz)
        count += on & hit
    own = height[rows, cols]
    supported = (np.isfinite(own) & (np.abs(own - z) <= dz)) | (count >= min_support)
    start, end = _groups(cells)
    highest = np.maximum.reduceat(np.where(supported, np.arange(n), -1), start)
    return np.arange(n) <= np.repeat(highest, end - start)


def _max3(a: np.ndarray) -> np.ndarray:
    """The max of each cell's 3x3 neighbourhood (the border, which no walk reaches, keeps its own value)."""
    out = a.copy()
    for da, db in np.ndindex(3, 3):
        out[1:-1, 1:-1] = np.maximum(out[1:-1, 1:-1], a[da:da + a.shape[0] - 2, db:db + a.shape[1] - 2])
    return out


def veil_mask(xyz: np.ndarray, cells: np.ndarray, w: int, ox: float, oy: float, res: float, sx: float, sy: float,
              sz: float, jump: float, eps0: float, delta: float, max_walk: float) -> np.ndarray:
    """filter_kernels.veil_mask, walking every ray from its point toward the sensor in half-cell steps (all rays at
    once, no coarse grid to skip by): a point goes where its ray passes below a confirmed cell top standing `jump`
    above it, within eps of one beside the point, or grazes one whose tops two cells nearer the point lie a jump
    lower."""
    n = len(cells)
    keep = np.ones(n, np.bool_)
    if n == 0:
        return keep
    rows, cols = cells // w, cells % w
    sc, sr = int(np.floor((sx - ox) / res)), int(np.floor((sy - oy) / res))
    r0, c0 = min(rows.min(), sr) - 2, min(cols.min(), sc) - 2
    shape = (max(rows.max() + 1, sr + 1) + 2 - r0, max(cols.max() + 1, sc + 1) + 2 - c0)
    top = np.full(shape, -np.inf)
    np.maximum.at(top, (rows - r0, cols - c0), xyz[2])
    near = np.zeros(shape, np.int64)
    for da, db in np.ndindex(3, 3):
        if (da, db) != (1, 1):
            near[1:-1, 1:-1] += top[da:da + shape[0] - 2, db:db + shape[1] - 2] >= top[1:-1, 1:-1] - jump
    solid = np.where(np.isfinite(top) & (near >= 2), top, -np.inf)
    solid3, top3 = _max3(solid), _max3(top)
    px, py, pz = xyz
    dx, dy = px - sx, py - sy
    d = np.sqrt(dx * dx + dy * dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (sz - pz) / d
        sec = np.sqrt(1.0 + slope * slope)
        length = np.minimum(np.minimum(max_walk, d - res), (xyz[2].max() - pz + eps0 + delta * d * sec * 2.0) / slope)
        ux, uy = -dx / d, -dy / d
    walking = (xyz[2].max() - pz > jump) & (d >= 3.0 * res) & (slope > 0.0)
    t = np.full(n, res)
    inv = 1.0 / res
    while (walking := walking & (t <= length)).any():
        i = np.flatnonzero(walking)
        qx, qy = px[i] + ux[i] * t[i], py[i] + uy[i] * t[i]
        c = np.floor((qx - ox) * inv).astype(np.int64) - c0
        r = np.floor((qy - oy) * inv).astype(np.int64) - r0
        zr = pz[i] + t[i] * slope[i]
        dq = d[i] - t[i]
        eps = eps0 + delta * np.sqrt(dq * dq + (sz - zr) * (sz - zr)) * sec[i]
        beside = t[i] <= 3.0 * res
        sq = np.where(beside, solid3[r, c], solid[r, c])
        hit = ((r + r0) * w + (c + c0) != cells[i]) & (sq >= pz[i] + jump) & (sq >= zr - eps)
        bc = np.floor((qx - ux[i] * 2.0 * res - ox) * inv).astype(np.int64) - c0
        br = np.floor((qy - uy[i] * 2.0 * res - oy) * inv).astype(np.int64) - r0
        below = (sq > zr) | beside
        drop = i[hit & (below | (top3[br, bc] < sq - jump))]
        keep[drop] = False
        walking[drop] = False
        t[i] += 0.5 * res
    return keep
