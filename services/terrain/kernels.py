"""Compiled (numba) inner loops of the terrain pipeline: region-of-interest mask, voxel grid, top-surface fusion
and plane-fit normals. Each one replaces a chain of numpy temporaries with one or two passes over the data.

They are compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles them all on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}
_SMALL_GROUP = 24  # cells with more points than this are sorted with np.argsort instead of insertion sort


@nb.njit(**_OPTS)
def roi_mask(xyz, ox, oy, oz, use_ellipse, ch, sh, fwd, radius, lateral, cx, cy, z_min, z_max, max_range,
             min_range):
    """Boolean keep-mask of (3, N) points: ellipse ahead of the sensor (or circle), z band, range band."""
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
def _sort_group_by_z(order, z, s, e):
    """Sort order[s:e] by z (insertion sort for the usual few points, argsort for crowded cells)."""
    if e - s > _SMALL_GROUP:
        seg = order[s:e].copy()
        zs = np.empty(e - s)
        for t in range(e - s):
            zs[t] = z[seg[t]]
        o = np.argsort(zs, kind="mergesort")
        for t in range(e - s):
            order[s + t] = seg[o[t]]
        return
    for a in range(s + 1, e):
        v = order[a]
        zv = z[v]
        b = a - 1
        while b >= s and z[order[b]] > zv:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v


@nb.njit(**_OPTS)
def _stable_order_by_cell(cell, m, kmin, kmax):
    """Indices of the m points with cell >= 0, stably sorted by cell: a counting sort over the occupied range
    of cell ids, or a merge sort when that range is much wider than the points (a sparse scan over a large
    map, where zeroing and summing the counts would cost more than sorting)."""
    n = len(cell)
    span = max(kmax - kmin + 1, 0)
    if span > 64 * m:
        valid = np.empty(m, np.int64)
        q = 0
        for i in range(n):
            if cell[i] >= 0:
                valid[q] = i
                q += 1
        keys = np.empty(m, np.int64)
        for q in range(m):
            keys[q] = cell[valid[q]]
        return valid[np.argsort(keys, kind="mergesort")]
    counts = np.zeros(span + 1, np.int64)
    for i in range(n):
        if cell[i] >= 0:
            counts[cell[i] - kmin + 1] += 1
    for k in range(span):
        counts[k + 1] += counts[k]
    order = np.empty(m, np.int64)
    for i in range(n):
        k = cell[i]
        if k >= 0:
            order[counts[k - kmin]] = i
            counts[k - kmin] += 1
    return order


@nb.njit(**_OPTS)
def voxel_grid(xyz, weights, has_weights, ox, oy, inv_res, h, w, leaf_z):
    """Average points per (map cell x leaf_z slice) voxel.

    Returns (centroids (3, M), weights (M,), cells (M,), outside): sorted by (cell, z); points outside the map
    are dropped and counted."""
    n = xyz.shape[1]
    cell = np.empty(n, np.int64)
    outside = 0
    zmin = np.inf
    kmin, kmax = h * w, -1
    for i in range(n):
        c = math.floor((xyz[0, i] - ox) * inv_res)
        r = math.floor((xyz[1, i] - oy) * inv_res)
        if c < 0 or c >= w or r < 0 or r >= h:
            cell[i] = -1
            outside += 1
            continue
        k = r * w + c
        cell[i] = k
        kmin = min(kmin, k)
        kmax = max(kmax, k)
        if xyz[2, i] < zmin:
            zmin = xyz[2, i]
    m = n - outside
    order = _stable_order_by_cell(cell, m, kmin, kmax)
    z = xyz[2]
    # walk the occupied cells in order (only where points landed: the counts array is not scanned again)
    out = np.empty((3, m))
    ow = np.empty(m)
    oc = np.empty(m, np.int64)
    nv = 0
    inv_leaf = 1.0 / leaf_z
    s = 0
    while s < m:
        k = cell[order[s]]
        e = s + 1
        while e < m and cell[order[e]] == k:
            e += 1
        _sort_group_by_z(order, z, s, e)
        a = s
        while a < e:
            iz = math.floor((z[order[a]] - zmin) * inv_leaf)
            sx = sy = sz = sw = 0.0
            b = a
            while b < e:
                p = order[b]
                if math.floor((z[p] - zmin) * inv_leaf) != iz:
                    break
                wp = weights[p] if has_weights else 1.0
                sx += xyz[0, p] * wp
                sy += xyz[1, p] * wp
                sz += z[p] * wp
                sw += wp
                b += 1
            out[0, nv] = sx / sw
            out[1, nv] = sy / sw
            out[2, nv] = sz / sw
            ow[nv] = sw
            oc[nv] = k
            nv += 1
            a = b
        s = e
    return out[:, :nv].copy(), ow[:nv].copy(), oc[:nv].copy(), outside


@nb.njit(**_OPTS)
def grid_neighbors(xyz, weights, has_weights, cell_size, max_cells):
    """Weight of the other points in each point's 3x3x3 block of coarse cells (a dense grid over the points'
    bounding box; the cell grows when the box would need more than max_cells cells)."""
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
def fuse_cells(cells, z, wts, height, variance, stamp, misses, pending, cell_version, tile_versions, tile_size,
               version, stamp_now, band, sensor_var, gate_sigma, gate_abs, min_variance, clear_after, min_weight,
               trigger, confirm_weight, confirm_new):
    """Top-surface fusion of points sorted by (cell, z) into the map layers, in place.

    Per cell: the weighted mean of the points within `band` of the cell's top point; a higher surface replaces
    the cell (at once when it rests on at least `confirm_weight` points, or `confirm_new` for a cell not
    known yet, else when the next scan confirms it, so a stray return invents nothing), a consistent one is averaged by inverse variance, a lower one only
    after `clear_after` consecutive contradicting scans. Returns the flat ids of the cells written (stamped with `version`) and of
    those among them whose height moved by more than `trigger` (or became known)."""
    n = len(cells)
    w = height.shape[1]
    changed = np.empty(n, np.int64)
    moved = np.empty(n, np.int64)
    nc = nm = 0
    s = 0
    while s < n:
        k = cells[s]
        e = s + 1
        while e < n and cells[e] == k:
            e += 1
        top = z[e - 1]
        sw = swz = swzz = 0.0
        for i in range(s, e):
            if z[i] >= top - band:
                sw += wts[i]
                swz += wts[i] * z[i]
                swzz += wts[i] * z[i] * z[i]
        s = e
        if sw < min_weight:
            continue
        r = k // w
        c = k - r * w
        zm = swz / sw
        spread = max(swzz / sw - zm * zm, 0.0)
        vm = (sensor_var + spread) / sw + min_variance
        h0 = np.float64(height[r, c])
        v0 = np.float64(variance[r, c])
        unknown = not math.isfinite(h0)
        if unknown or not math.isfinite(v0):
            v0 = 1.0
        gate = gate_sigma * math.sqrt(v0 + vm) + gate_abs
        higher = unknown or zm > h0 + gate
        lower = (not unknown) and zm < h0 - gate
        if higher:
            pz = pending[r, c]
            weak = sw < (confirm_new if unknown else confirm_weight)
            if weak and not (math.isfinite(pz) and abs(zm - pz) <= gate):
                pending[r, c] = zm
                continue
            new_h, new_v = zm, vm
            misses[r, c] = 0
        elif lower:
            mc = misses[r, c] + 1
            if mc >= clear_after:
                new_h, new_v = zm, vm
                misses[r, c] = 0
            else:
                misses[r, c] = min(mc, 255)
                continue
        else:
            fv = 1.0 / (1.0 / v0 + 1.0 / vm)
            new_h = (h0 / v0 + zm / vm) * fv
            new_v = fv
            misses[r, c] = 0
        pending[r, c] = np.nan
        height[r, c] = new_h
        variance[r, c] = max(new_v, min_variance)
        stamp[r, c] = stamp_now
        cell_version[r, c] = version
        tile_versions[r // tile_size, c // tile_size] = version
        changed[nc] = k
        nc += 1
        if unknown or abs(new_h - h0) > trigger:
            moved[nm] = k
            nm += 1
    return changed[:nc], moved[:nm]


@nb.njit(inline="always", **_OPTS)
def _integral_row(t, slots, zr, ref, i):
    """Row i + 1 of the summed-area tables of the window moments (1, u, v, uu, uv, vv, z, zu, zv, zz), written
    into ring slot (i + 1) % slots from slot i % slots: the tables are streamed a row at a time, so the working
    set is 2k + 2 rows (cache-resident) instead of the whole bounding box."""
    we = zr.shape[1]
    src, dst = i % slots, (i + 1) % slots
    fi = np.float64(i)
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = 0.0
    for j in range(we):
        if math.isfinite(zr[i, j]):
            fj = np.float64(j)
            zz = np.float64(zr[i, j]) - ref
            a0 += 1.0
            a1 += fj
            a2 += fi
            a3 += fj * fj
            a4 += fj * fi
            a5 += fi * fi
            a6 += zz
            a7 += zz * fj
            a8 += zz * fi
            a9 += zz * zz
        t[dst, j + 1, 0] = t[src, j + 1, 0] + a0
        t[dst, j + 1, 1] = t[src, j + 1, 1] + a1
        t[dst, j + 1, 2] = t[src, j + 1, 2] + a2
        t[dst, j + 1, 3] = t[src, j + 1, 3] + a3
        t[dst, j + 1, 4] = t[src, j + 1, 4] + a4
        t[dst, j + 1, 5] = t[src, j + 1, 5] + a5
        t[dst, j + 1, 6] = t[src, j + 1, 6] + a6
        t[dst, j + 1, 7] = t[src, j + 1, 7] + a7
        t[dst, j + 1, 8] = t[src, j + 1, 8] + a8
        t[dst, j + 1, 9] = t[src, j + 1, 9] + a9


@nb.njit(inline="always", **_OPTS)
def _box(t, q, ia, ib, ja, jb):
    return t[ib, jb, q] - t[ia, jb, q] - t[ib, ja, q] + t[ia, ja, q]


@nb.njit(**_OPTS)
def _band_fit(zr, i, j, k, res, band, min_cells):
    """(ok, a, b) of a plane fitted to the window cells within `band` of cell (i, j)'s height."""
    he, we = zr.shape
    zc = np.float64(zr[i, j])
    n = sx = sy = sxx = sxy = syy = sz = sxz = syz = 0.0
    for u in range(max(i - k, 0), min(i + k + 1, he)):
        y = (u - i) * res
        for v in range(max(j - k, 0), min(j + k + 1, we)):
            if not math.isfinite(zr[u, v]):
                continue
            zz = np.float64(zr[u, v]) - zc
            if abs(zz) > band:
                continue
            x = (v - j) * res
            n += 1.0
            sx += x
            sy += y
            sxx += x * x
            sxy += x * y
            syy += y * y
            sz += zz
            sxz += x * zz
            syz += y * zz
    if n < min_cells:
        return False, 0.0, 0.0
    mx, my, mz = sx / n, sy / n, sz / n
    cxx = sxx / n - mx * mx
    cxy = sxy / n - mx * my
    cyy = syy / n - my * my
    cxz = sxz / n - mx * mz
    cyz = syz / n - my * mz
    det = cxx * cyy - cxy * cxy
    if det <= (0.25 * res * res) ** 2:
        return False, 0.0, 0.0
    return True, (cyy * cxz - cxy * cyz) / det, (cxx * cyz - cxy * cxz) / det


@nb.njit(inline="always", **_OPTS)
def _window_fit(t, sa, sb, ja, jb, qi, qj, res, res2, det_min, min_cells):
    """(ok, a, b, z, s2, q) of the least-squares plane z = a x + b y + c over the known cells of a summed-area
    box: z its height at cell (qi, qj) (about the moments' reference), s2 the residual variance per cell (m^2,
    n - 3 degrees of freedom), q = n * the smallest eigenvalue of the cells' xy covariance (m^2): the noise
    variance over q is the variance of the fitted slope in its worst direction."""
    n = _box(t, 0, sa, sb, ja, jb)
    if n < min_cells:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    inv = 1.0 / n
    mu, mv, mz = _box(t, 1, sa, sb, ja, jb) * inv, _box(t, 2, sa, sb, ja, jb) * inv, _box(t, 6, sa, sb, ja, jb) * inv
    cxx = (_box(t, 3, sa, sb, ja, jb) * inv - mu * mu) * res2
    cxy = (_box(t, 4, sa, sb, ja, jb) * inv - mu * mv) * res2
    cyy = (_box(t, 5, sa, sb, ja, jb) * inv - mv * mv) * res2
    det = cxx * cyy - cxy * cxy
    if det <= det_min:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    cxz = (_box(t, 7, sa, sb, ja, jb) * inv - mu * mz) * res
    cyz = (_box(t, 8, sa, sb, ja, jb) * inv - mv * mz) * res
    a = (cyy * cxz - cxy * cyz) / det
    b = (cxx * cyz - cxy * cxz) / det
    resid = max((_box(t, 9, sa, sb, ja, jb) * inv - mz * mz) - a * cxz - b * cyz, 0.0)
    half = 0.5 * (cxx + cyy)
    lam = half - math.sqrt(max(half * half - det, 0.0))
    zq = mz + (a * (qj - mu) + b * (qi - mv)) * res
    return True, a, b, zq, resid * n / max(n - 3.0, 1.0), n * lam


@nb.njit(inline="always", **_OPTS)
def _consensus(ok, a, b, s2, z, zc, s2_max, agree):
    """(residual, a, b) of the candidate windows that fit the cell's facet: among those `ok` with a residual
    variance within s2_max, scored by that residual plus the square of the plane's miss of the cell's
    neighbourhood height zc, the mean slope of those scoring within `agree` times the best (residual inf when
    none qualifies)."""
    best = np.inf
    for q in range(9):
        if ok[q] and s2[q] <= s2_max:
            best = min(best, s2[q] + (zc - z[q]) * (zc - z[q]))
    if not best < np.inf:
        return np.inf, 0.0, 0.0
    sw = sa = sb = sr = 0.0
    for q in range(9):
        if ok[q] and s2[q] <= s2_max:
            sc = s2[q] + (zc - z[q]) * (zc - z[q])
            if sc <= agree * best:
                wq = 1.0 / max(sc, 1e-12)
                sw += wq
                sa += wq * a[q]
                sb += wq * b[q]
                sr += wq * s2[q]
    return sr / sw, sa / sw, sb / sw


@nb.njit(**_OPTS)
def plane_normals(height, normal, level, cell_version, tile_versions, tile_size, version, r0, r1, c0, c1, k, res,
                  min_cells, edge_band, edge_rms, tol, changed, noise, min_spread, kink, agree):
    """Normals of cells [r0, r1) x [c0, c1) from plane fits over the facet each cell is on (summed-area tables).

    A cell's candidates are the (2k+1)^2 windows centred on it and on the cells k away in each of the eight
    directions (each window holds the cell). A window is out when its cells spread too little to pin a slope
    (n times the smallest eigenvalue of their xy covariance below `min_spread` of a full window's) or when it
    holds a kink (a residual more than `kink` times, in rms, the least residual of the cell's windows, or
    `noise`). The rest are scored by residual variance plus the square of the plane's miss of the cell's 3 x 3
    mean height, and the slopes of those within `agree` times the best score are averaged (by inverse score):
    at a crest or a toe the windows on the cell's own facet fit best, so the normal reads that facet's slope
    rather than a blend. Where no radius-k window qualifies (sparse scan lines at grazing incidence), windows
    of radius 2k, 2k apart, are tried; failing both, the normal stays unknown (NaN: the height is known, its
    slope is not). A winner leaving more than `edge_rms` of residual (a step edge) is refitted with the cells
    within `edge_band` of the cell's height.

    `level` (per cell, kept by the caller between calls on one map) records which windows gave the normal: 0
    radius k, 1 radius 2k or none, 2 not known. A cell is refitted when a `changed` flat cell id lies within
    2k of it (the farthest a radius-k candidate reads), or within 4k unless its level is 0 (all cells when
    `changed` is empty): that gives what a full refit gives. Cells whose normal moved by more than `tol` (per
    component) are stamped with `version`; returns how many."""
    hh, ww = height.shape
    k2 = 2 * k
    reach = 2 * k2
    e0, e1 = max(r0 - reach, 0), min(r1 + reach, hh)
    f0, f1 = max(c0 - reach, 0), min(c1 + reach, ww)
    zr = height[e0:e1, f0:f1]
    he, we = zr.shape
    ref = np.nan  # the first known height: moments about it keep their precision
    for q in range(he * we):
        if math.isfinite(zr[q // we, q % we]):
            ref = np.float64(zr[q // we, q % we])
            break
    if not math.isfinite(ref):
        return 0
    slots = 2 * reach + 2
    t = np.zeros((slots, we + 1, 10))
    done = 0  # summed-area rows 0..done are in the ring
    near = np.zeros((he + 1, we + 1), np.int32)  # summed-area table of the changed cells
    anywhere = changed.size == 0
    if not anywhere:
        for q in range(changed.size):
            rr, cc = changed[q] // ww - e0, changed[q] % ww - f0
            if 0 <= rr < he and 0 <= cc < we:
                near[rr + 1, cc + 1] += 1
        for i in range(he):
            acc = 0
            for j in range(we):
                acc += near[i + 1, j + 1]
                near[i + 1, j + 1] = near[i, j + 1] + acc
    fs = 2 * k + 1  # ring of radius-k fits centred on rows i - k .. i + k
    fa = np.zeros((fs, we))
    fb = np.zeros((fs, we))
    fz = np.zeros((fs, we))  # the plane's height at the window's centre cell
    fr = np.full((fs, we), np.inf)  # residual variance (inf: no fit)
    fq = np.zeros((fs, we))
    fdone = -1  # fits of rows .. fdone are in their ring
    fs2 = 2 * k2 + 1  # radius-2k fits, made when a cell first needs them, for rows i - 2k .. i + 2k
    m_row = np.full(fs2, -1, np.int64)
    m_done = np.zeros((fs2, we), np.bool_)
    m_a, m_b, m_z = np.zeros((fs2, we)), np.zeros((fs2, we)), np.zeros((fs2, we))
    m_s, m_q = np.full((fs2, we), np.inf), np.zeros((fs2, we))
    w_ok = np.zeros(9, np.bool_)  # the radius-2k candidates of one cell
    w_a, w_b, w_s, w_z = np.zeros(9), np.zeros(9), np.zeros(9), np.zeros(9)
    det_min = (0.25 * res * res) ** 2
    rms2 = edge_rms * edge_rms
    res2 = res * res
    noise2 = noise * noise
    side = 2 * k + 1  # a window of radius k with every cell known pins the slope with n * var = q_full:
    q_min = min_spread * side * side * res2 * (side * side - 1) / 12.0  # less than this share of it: too sparse
    kink2 = kink * kink
    jc0, jc1 = max(c0 - f0 - k, 0), min(c1 - f0 + k, we)
    counts = np.zeros(r1 - r0, np.int64)
    for ri in range(r1 - r0):
        i = r0 - e0 + ri
        while done < min(i + reach + 1, he):
            _integral_row(t, slots, zr, ref, done)
            done += 1
        if fdone < i - k - 1:
            fdone = i - k - 1
        while fdone < min(i + k, he - 1):
            fdone += 1
            g = fdone
            slot = g % fs
            ia, ib = max(g - k, 0), min(g + k + 1, he)
            sa, sb = ia % slots, ib % slots
            na, nb_ = max(g - reach - k, 0), min(g + reach + k + 1, he)
            for j in range(jc0, jc1):
                fr[slot, j] = np.inf
                if not anywhere:
                    ja, jb = max(j - reach - k, 0), min(j + reach + k + 1, we)
                    if near[nb_, jb] - near[na, jb] - near[nb_, ja] + near[na, ja] == 0:
                        continue
                ok, a, b, zq, s2, q = _window_fit(t, sa, sb, max(j - k, 0), min(j + k + 1, we), g, j, res, res2,
                                                  det_min, min_cells)
                if ok:
                    fa[slot, j], fb[slot, j], fz[slot, j], fr[slot, j], fq[slot, j] = a, b, zq, s2, q
        ia4, ib4 = max(i - reach, 0), min(i + reach + 1, he)
        ia2, ib2 = max(i - k2, 0), min(i + k2 + 1, he)
        cnt = 0
        for j in range(c0 - f0, c1 - f0):
            r, c = e0 + i, f0 + j
            if not anywhere:
                ja, jb = max(j - k2, 0), min(j + k2 + 1, we)
                if near[ib2, jb] - near[ia2, jb] - near[ib2, ja] + near[ia2, ja] == 0:
                    if level[r, c] == 0:
                        continue
                    ja, jb = max(j - reach, 0), min(j + reach + 1, we)
                    if near[ib4, jb] - near[ia4, jb] - near[ib4, ja] + near[ia4, ja] == 0:
                        continue
            lv = 0
            if not math.isfinite(zr[i, j]):
                nx = ny = nz = np.nan
            else:
                # the 3 x 3 cells around the cell: a candidate plane must pass through their mean height
                la, lb = (i - 1 if i > 0 else 0) % slots, min(i + 2, he) % slots
                lja, ljb = max(j - 1, 0), min(j + 2, we)
                inv3 = 1.0 / _box(t, 0, la, lb, lja, ljb)
                zc = _box(t, 6, la, lb, lja, ljb) * inv3
                uc, vc = _box(t, 1, la, lb, lja, ljb) * inv3, _box(t, 2, la, lb, lja, ljb) * inv3
                floor = np.inf  # the least residual of any window: the noise a window on one facet leaves
                for q2 in range(9):
                    g, h = i + (q2 // 3 - 1) * k, j + (q2 % 3 - 1) * k
                    w_ok[q2] = False
                    if 0 <= g < he and 0 <= h < we:
                        gs = g % fs
                        s2 = fr[gs, h]
                        floor = min(floor, s2)
                        if s2 < np.inf:
                            w_a[q2], w_b[q2], w_s[q2] = fa[gs, h], fb[gs, h], s2
                            w_z[q2] = fz[gs, h] + (fa[gs, h] * (uc - h) + fb[gs, h] * (vc - g)) * res
                            w_ok[q2] = fq[gs, h] >= q_min
                best, a, b = _consensus(w_ok, w_a, w_b, w_s, w_z, zc, kink2 * max(floor, noise2), agree)
                if not best < np.inf:
                    lv = 1
                    for q2 in range(9):
                        g, h = i + (q2 // 3 - 1) * k2, j + (q2 % 3 - 1) * k2
                        w_ok[q2] = False
                        if g < 0 or g >= he or h < 0 or h >= we:
                            continue
                        gs = g % fs2
                        if m_row[gs] != g:  # the slot held an older row: forget its fits
                            m_row[gs] = g
                            m_done[gs, :] = False
                        if not m_done[gs, h]:
                            ok, wa, wb, zq, s2, q = _window_fit(t, max(g - k2, 0) % slots,
                                                                min(g + k2 + 1, he) % slots, max(h - k2, 0),
                                                                min(h + k2 + 1, we), g, h, res, res2, det_min,
                                                                min_cells)
                            m_done[gs, h] = True
                            m_s[gs, h] = s2 if ok else np.inf
                            m_a[gs, h], m_b[gs, h], m_z[gs, h], m_q[gs, h] = wa, wb, zq, q
                        s2 = m_s[gs, h]
                        if s2 < np.inf:
                            floor = min(floor, s2)
                            w_ok[q2] = m_q[gs, h] >= q_min
                            w_a[q2], w_b[q2], w_s[q2] = m_a[gs, h], m_b[gs, h], s2
                            w_z[q2] = m_z[gs, h] + (m_a[gs, h] * (uc - h) + m_b[gs, h] * (vc - g)) * res
                    best, a, b = _consensus(w_ok, w_a, w_b, w_s, w_z, zc, kink2 * max(floor, noise2), agree)
                if edge_band > 0 and (rms2 < best < np.inf or (not best < np.inf and rms2 < fr[i % fs, j] < np.inf)):
                    # a step edge: in the windows that fit best, or (none fitting) in the cell's own window
                    ok, ea, eb = _band_fit(zr, i, j, k, res, edge_band, min_cells)
                    if ok:
                        best, a, b = 0.0, ea, eb
                if best < np.inf:
                    inv_norm = 1.0 / math.sqrt(a * a + b * b + 1.0)
                    nx, ny, nz = -a * inv_norm, -b * inv_norm, inv_norm
                else:  # no window pins the slope (a lone scan line): the height is known, its slope is not
                    nx = ny = nz = np.nan
            level[r, c] = lv
            ox, oy = normal[r, c, 0], normal[r, c, 1]
            moved = (math.isfinite(nx) != math.isfinite(ox)) or (
                math.isfinite(nx) and (abs(nx - ox) > tol or abs(ny - oy) > tol))
            normal[r, c, 0] = nx
            normal[r, c, 1] = ny
            normal[r, c, 2] = nz
            if moved:
                cell_version[r, c] = version
                tile_versions[r // tile_size, c // tile_size] = version
                cnt += 1
        counts[ri] = cnt
    return counts.sum()


@nb.njit(**_OPTS)
def _cell_ranges(cells, r0, c0, bh, bw, w):
    """start/end index of each bbox cell's points in a cell-sorted batch (-1 where it has none)."""
    start = np.full((bh, bw), -1, np.int64)
    end = np.full((bh, bw), -1, np.int64)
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
def wall_cells(z, wts, cells, band, fraction):
    """Keep-mask without the cells that hold a wall face: points running more than 2 * band below the cell's
    top with less than `fraction` of the weight within `band` of it (a vertical side, spilled into the cell
    beside an edge by range noise, would otherwise lend it the top's height)."""
    n = len(cells)
    keep = np.ones(n, np.bool_)
    s = 0
    while s < n:
        e = s + 1
        while e < n and cells[e] == cells[s]:
            e += 1
        top = z[e - 1]
        if top - z[s] > 2.0 * band:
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
    within `dz`; unsupported tops (dust, spikes) are dropped until a supported point is reached."""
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
    grazing incidence (the far side of a crest), not an occluder."""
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
