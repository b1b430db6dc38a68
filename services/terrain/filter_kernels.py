"""Compiled (numba) point filters of the terrain pipeline: region-of-interest mask, outlier neighbour weights, wall
cells, surface support and the veil mask (the voxel grid is in voxel_kernels), each one or two passes over the
data instead of a chain of numpy temporaries, and each equal to the plain numpy statement of its rule in
filter_reference.

Compiled on first use (cached on disk where the package directory is writable); ``pipeline.warm_up()`` compiles
them all on a tiny map, so a service pays that at start, not on its first scan."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}


@nb.njit(**_OPTS)
def select_points(xyz, weights, has_weights, cells, has_cells, keep):
    """(xyz (3, M), weights (M,), cells (M,)) of the points where `keep` is True, in their order: one pass over
    a batch's arrays instead of a numpy boolean index per array (weights, cells empty where the batch has none).

    Reference: services.terrain.filter_reference:select_points"""
    n = keep.size
    m = 0
    for i in range(n):
        m += keep[i]
    out = np.empty((3, m))
    ow = np.empty(m if has_weights else 0)
    oc = np.empty(m if has_cells else 0, np.int64)
    q = 0
    for i in range(n):
        if keep[i]:
            out[0, q], out[1, q], out[2, q] = xyz[0, i], xyz[1, i], xyz[2, i]
            if has_weights:
                ow[q] = weights[i]
            if has_cells:
                oc[q] = cells[i]
            q += 1
    return out, ow, oc


@nb.njit(**_OPTS)
def roi_mask(xyz, ox, oy, oz, use_ellipse, ch, sh, fwd, radius, lateral, cx, cy, z_min, z_max, max_range,
             min_range):
    """Boolean keep-mask of (3, N) points: ellipse ahead of the sensor (or circle), z band, range band.
    Reference: services.terrain.filter_reference:roi_mask"""
    n = xyz.shape[1]
    keep = np.empty(n, np.bool_)
    inv_r = 1.0 / radius
    inv_l = 1.0 / lateral if lateral > 0 else 0.0
    r2 = radius * radius
    mr2 = max_range * max_range
    nr2 = min_range * min_range
    ex0, ey0 = ox + fwd * ch, oy + fwd * sh
    for i in range(n):
        x, y, z = xyz[0, i], xyz[1, i], xyz[2, i]
        if use_ellipse:
            ex, ey = x - ex0, y - ey0
            u = (ex * ch + ey * sh) * inv_r
            v = (ey * ch - ex * sh) * inv_l
            k = u * u + v * v <= 1.0
        else:
            ex, ey = x - cx, y - cy
            k = ex * ex + ey * ey <= r2
        dz = z - oz
        k = k and dz >= z_min and dz <= z_max
        if k and (max_range > 0 or min_range > 0):
            rx, ry = x - ox, y - oy
            d2 = rx * rx + ry * ry + dz * dz
            k = (max_range <= 0 or d2 <= mr2) and d2 >= nr2
        keep[i] = k
    return keep


@nb.njit(**_OPTS)
def grid_neighbors(xyz, weights, has_weights, cell_size, max_cells):
    """Weight of the other points in each point's 3x3x3 block of coarse cells (a dense grid over the points'
    bounding box; the cell grows when the box would need more than max_cells cells).
    Reference: services.terrain.filter_reference:grid_neighbors"""
    n = xyz.shape[1]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = np.inf
        hi[a] = -np.inf
    for i in range(n):
        for a in range(3):
            lo[a] = min(lo[a], xyz[a, i])
            hi[a] = max(hi[a], xyz[a, i])
    cs = cell_size
    dims = np.empty(3, np.int64)
    for _ in range(8):
        for a in range(3):
            dims[a] = math.floor((hi[a] - lo[a]) / cs) + 3
        total = dims[0] * dims[1] * dims[2]
        if total <= max_cells:
            break
        cs *= (total / max_cells) ** (1.0 / 3.0) * 1.05
    inv = 1.0 / cs
    occ = np.zeros((dims[2], dims[1], dims[0]), np.float32)
    idx = np.empty((3, n), np.int64)
    for i in range(n):
        for a in range(3):
            idx[a, i] = math.floor((xyz[a, i] - lo[a]) * inv) + 1
        occ[idx[2, i], idx[1, i], idx[0, i]] += weights[i] if has_weights else 1.0
    out = np.empty(n)
    for i in range(n):
        x, y, z = idx[0, i], idx[1, i], idx[2, i]
        acc = 0.0
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    acc += occ[z + dz, y + dy, x + dx]
        out[i] = acc - (weights[i] if has_weights else 1.0)
    return out


@nb.njit(**_OPTS)
def _cell_ranges(cells, r0, c0, bh, bw, w):
    """start/end index of each bbox cell's points in a cell-sorted batch (start -1 where it has none, and end
    unset: only the bbox's few occupied cells are written, so the rest is not filled twice)."""
    start = np.full((bh, bw), -1, np.int32)
    end = np.empty((bh, bw), np.int32)
    n = len(cells)
    for i in range(n):
        r = cells[i] // w - r0
        c = cells[i] % w - c0
        if start[r, c] < 0:
            start[r, c] = i
        end[r, c] = i + 1
    return start, end


@nb.njit(**_OPTS)
def _bbox(cells, w):
    r0 = c0 = 1 << 62
    r1 = c1 = -1
    for i in range(len(cells)):
        r = cells[i] // w
        c = cells[i] % w
        r0, r1, c0, c1 = min(r0, r), max(r1, r), min(c0, c), max(c1, c)
    return r0, r1 + 1, c0, c1 + 1


@nb.njit(**_OPTS)
def wall_cells(z, wts, cells, band, fraction, keep_above):
    """Keep-mask without the cells that hold a wall face: points running more than 2 * band below the cell's
    top with less than `fraction` of the weight within `band` of it (a vertical side, spilled into the cell
    beside an edge by range noise, would otherwise lend it the top's height). A face whose top reaches
    `keep_above` rises past the sensor's crop: a wall taller than what is kept, which stays in the map.
    Reference: services.terrain.filter_reference:wall_cells"""
    n = len(cells)
    keep = np.ones(n, np.bool_)
    s = 0
    while s < n:
        e = s + 1
        while e < n and cells[e] == cells[s]:
            e += 1
        top = z[e - 1]
        if top - z[s] > 2.0 * band and top < keep_above:
            sw = sw_all = 0.0
            for i in range(s, e):
                sw_all += wts[i]
                if z[i] >= top - band:
                    sw += wts[i]
            if sw < fraction * sw_all:
                for i in range(s, e):
                    keep[i] = False
        s = e
    return keep


@nb.njit(**_OPTS)
def surface_support(z, cells, height, radius, dz, min_support):
    """Keep-mask of cell-sorted points: from each cell's top down, a point needs `min_support` neighbouring cells
    (within `radius` cells) holding a point or a mapped height within `dz` of it, or its own cell's mapped height
    within `dz`; unsupported tops (dust, spikes) are dropped until a supported point is reached.
    Reference: services.terrain.filter_reference:surface_support"""
    n = len(cells)
    keep = np.ones(n, np.bool_)
    if n == 0:
        return keep
    h, w = height.shape
    r0, r1, c0, c1 = _bbox(cells, w)
    r0, c0 = max(r0 - radius, 0), max(c0 - radius, 0)
    r1, c1 = min(r1 + radius, h), min(c1 + radius, w)
    start, end = _cell_ranges(cells, r0, c0, r1 - r0, c1 - c0, w)
    s = 0
    while s < n:
        k = cells[s]
        e = s + 1
        while e < n and cells[e] == k:
            e += 1
        r, c = k // w, k % w
        h0 = height[r, c]
        for i in range(e - 1, s - 1, -1):
            zi = z[i]
            if math.isfinite(h0) and abs(h0 - zi) <= dz:
                break
            count = 0
            for rr in range(max(r - radius, 0), min(r + radius + 1, h)):
                for cc in range(max(c - radius, 0), min(c + radius + 1, w)):
                    if rr == r and cc == c:
                        continue
                    hm = height[rr, cc]
                    hit = math.isfinite(hm) and abs(hm - zi) <= dz
                    if not hit:
                        a = start[rr - r0, cc - c0]
                        if a >= 0:
                            for j in range(a, end[rr - r0, cc - c0]):
                                if abs(z[j] - zi) <= dz:
                                    hit = True
                                    break
                    if hit:
                        count += 1
                if count >= min_support:
                    break
            if count >= min_support:
                break
            keep[i] = False
        s = e
    return keep


@nb.njit(**_OPTS)
def veil_mask(xyz, cells, w, ox, oy, res, sx, sy, sz, jump, eps0, delta, max_walk):
    """Keep-mask against mixed pixels and returns from behind a surface: a point is dropped when the ray from
    the sensor (sx, sy, sz) to it passes within eps of, or below, a surface of this scan that stands more than
    `jump` above the point (eps = eps0 + the width of one return's footprint `delta` at that range). Surfaces are
    the batch's cell tops that neighbouring tops confirm (widened by one cell within 3 cells of the point, where
    a mixed pixel just behind a rim lies); a coarse max grid lets the walk skip where nothing is high. A surface
    the ray only grazes counts when it is an edge: the batch's tops two cells nearer the point stand more than
    `jump` below it (or are not seen); a slope that rises there as well is the point's own surface, seen at
    grazing incidence (the far side of a crest), not an occluder.
    Reference: services.terrain.filter_reference:veil_mask"""
    n = len(cells)
    keep = np.ones(n, np.bool_)
    if n == 0:
        return keep
    r0, r1, c0, c1 = _bbox(cells, w)
    sc, sr = int(math.floor((sx - ox) / res)), int(math.floor((sy - oy) / res))
    r0, r1, c0, c1 = min(r0, sr) - 2, max(r1, sr + 1) + 2, min(c0, sc) - 2, max(c1, sc + 1) + 2
    bh, bw = r1 - r0, c1 - c0
    top = np.full((bh, bw), -np.inf)
    zmax = -np.inf
    for i in range(n):
        r = cells[i] // w - r0
        c = cells[i] % w - c0
        if xyz[2, i] > top[r, c]:
            top[r, c] = xyz[2, i]
        zmax = max(zmax, xyz[2, i])
    solid = np.full((bh, bw), -np.inf)  # tops that two neighbouring tops confirm: a lone return shadows nothing
    B = 8  # coarse block (cells); `coarse` holds the max of `solid` over each block and its neighbours
    ch, cw = bh // B + 1, bw // B + 1
    blk = np.full((ch, cw), -np.inf)
    for i in range(n):
        r = cells[i] // w - r0
        c = cells[i] % w - c0
        t0 = top[r, c]
        if solid[r, c] == t0 or xyz[2, i] != t0:
            continue
        k = 0
        for a in range(-1, 2):
            for b in range(-1, 2):
                if (a != 0 or b != 0) and top[r + a, c + b] >= t0 - jump:
                    k += 1
        if k >= 2:
            solid[r, c] = t0
            blk[r // B, c // B] = max(blk[r // B, c // B], t0)
    coarse = np.full((ch, cw), -np.inf)
    for r in range(ch):
        for c in range(cw):
            m = -np.inf
            for a in range(max(r - 1, 0), min(r + 2, ch)):
                for b in range(max(c - 1, 0), min(c + 2, cw)):
                    m = max(m, blk[a, b])
            coarse[r, c] = m
    inv = 1.0 / res
    fine, skip = 0.5 * res, 0.5 * B * res
    for i in range(n):
        px, py, pz = xyz[0, i], xyz[1, i], xyz[2, i]
        if zmax - pz <= jump:
            continue
        dx, dy = px - sx, py - sy
        d = math.sqrt(dx * dx + dy * dy)
        if d < 3.0 * res:
            continue
        slope = (sz - pz) / d
        if slope <= 0.0:
            continue
        sec = math.sqrt(1.0 + slope * slope)
        length = min(max_walk, d - res, (zmax - pz + eps0 + delta * d * sec * 2.0) / slope)
        ux, uy = -dx / d, -dy / d
        own = cells[i]
        t = res
        while t <= length:
            qx, qy = px + ux * t, py + uy * t
            c = int(math.floor((qx - ox) * inv)) - c0
            r = int(math.floor((qy - oy) * inv)) - r0
            zr = pz + t * slope
            dq = d - t
            eps = eps0 + delta * math.sqrt(dq * dq + (sz - zr) * (sz - zr)) * sec
            cm = coarse[r // B, c // B]
            if cm < pz + jump or cm < zr - eps:
                t += skip
                continue
            if (r + r0) * w + (c + c0) != own:
                sq = solid[r, c]  # the surface the ray passes over here; near the point, within one cell
                if t <= 3.0 * res:
                    for a in range(-1, 2):
                        for b in range(-1, 2):
                            sq = max(sq, solid[r + a, c + b])
                if sq >= pz + jump and sq >= zr - eps:
                    if sq > zr or t <= 3.0 * res:
                        keep[i] = False  # the ray passes below the surface, or grazes it right beside the point
                        break
                    # the ray grazes it: an edge (mixed pixels behind it) when the surface two cells nearer the
                    # point stands a jump lower or is not seen, a slope seen at grazing incidence when it rises
                    # there as well (those points are the surface itself)
                    bc = int(math.floor((qx - ux * 2.0 * res - ox) * inv)) - c0
                    br = int(math.floor((qy - uy * 2.0 * res - oy) * inv)) - r0
                    before = -np.inf
                    for a in range(-1, 2):
                        for b in range(-1, 2):
                            before = max(before, top[br + a, bc + b])
                    if before < sq - jump:
                        keep[i] = False
                        break
            t += fine
    return keep
