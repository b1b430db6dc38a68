"""Compiled (numba) plane-fit normals: per cell, the best-fitting of the plane windows around it, from
summed-area tables of the window moments streamed a row at a time.

They are compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles them all on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}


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


@nb.njit(inline="always", **_OPTS)
def _solve(n, su, sv, suu, suv, svv, sz, szu, szv, szz, qi, qj, res, res2, det_min, min_cells):
    """(ok, a, b, z, s2, q) of the least-squares plane z = a x + b y + c through cells given by their moments
    (n and the sums of u, v, uu, uv, vv, z, zu, zv, zz; u, v column and row in cells, z about a reference): z its
    height at cell (qi, qj), s2 the residual variance per cell (m^2, n - 3 degrees of freedom), q = n * the
    smallest eigenvalue of the cells' xy covariance (m^2): the noise variance over q is the variance of the
    fitted slope in its worst direction."""
    if n < min_cells:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    inv = 1.0 / n
    mu, mv, mz = su * inv, sv * inv, sz * inv
    cxx = (suu * inv - mu * mu) * res2
    cxy = (suv * inv - mu * mv) * res2
    cyy = (svv * inv - mv * mv) * res2
    det = cxx * cyy - cxy * cxy
    if det <= det_min:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    cxz = (szu * inv - mu * mz) * res
    cyz = (szv * inv - mv * mz) * res
    a = (cyy * cxz - cxy * cyz) / det
    b = (cxx * cyz - cxy * cxz) / det
    resid = max((szz * inv - mz * mz) - a * cxz - b * cyz, 0.0)
    half = 0.5 * (cxx + cyy)
    lam = half - math.sqrt(max(half * half - det, 0.0))
    zq = mz + (a * (qj - mu) + b * (qi - mv)) * res
    return True, a, b, zq, resid * n / max(n - 3.0, 1.0), n * lam


@nb.njit(inline="always", **_OPTS)
def _window_fit(t, sa, sb, ja, jb, qi, qj, res, res2, det_min, min_cells):
    """_solve over the known cells of the summed-area box of ring rows sa..sb and columns ja..jb."""
    n = _box(t, 0, sa, sb, ja, jb)
    if n < min_cells:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    return _solve(n, _box(t, 1, sa, sb, ja, jb), _box(t, 2, sa, sb, ja, jb), _box(t, 3, sa, sb, ja, jb),
                  _box(t, 4, sa, sb, ja, jb), _box(t, 5, sa, sb, ja, jb), _box(t, 6, sa, sb, ja, jb),
                  _box(t, 7, sa, sb, ja, jb), _box(t, 8, sa, sb, ja, jb), _box(t, 9, sa, sb, ja, jb), qi, qj, res,
                  res2, det_min, min_cells)


@nb.njit(**_OPTS)
def _band_fit(zr, i, j, k, res, res2, band, det_min, min_cells):
    """(ok, a, b): _solve over the cells of cell (i, j)'s radius-k window within `band` of its height."""
    he, we = zr.shape
    zc = np.float64(zr[i, j])
    n = su = sv = suu = suv = svv = sz = szu = szv = szz = 0.0
    for r in range(max(i - k, 0), min(i + k + 1, he)):
        fv = np.float64(r - i)
        for c in range(max(j - k, 0), min(j + k + 1, we)):
            if not math.isfinite(zr[r, c]):
                continue
            zz = np.float64(zr[r, c]) - zc
            if abs(zz) > band:
                continue
            fu = np.float64(c - j)
            n += 1.0
            su += fu
            sv += fv
            suu += fu * fu
            suv += fu * fv
            svv += fv * fv
            sz += zz
            szu += zz * fu
            szv += zz * fv
            szz += zz * zz
    ok, a, b, _, _, _ = _solve(n, su, sv, suu, suv, svv, sz, szu, szv, szz, 0.0, 0.0, res, res2, det_min, min_cells)
    return ok, a, b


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


_A, _B, _Z, _S, _Q = 0, 1, 2, 3, 4  # the fields of a cached window fit (_S inf: no fit)


@nb.njit(inline="always", **_OPTS)
def _ring_slot(tag, done, lv, g, radius):
    """The slot of row g in level lv's ring of window fits, which holds the 2 * radius + 1 rows of window
    centres the candidates of one row of cells span (a slot taken over from an older row forgets its fits)."""
    s = g % (2 * radius + 1)
    if tag[lv, s] != g:
        tag[lv, s] = g
        done[lv, s, :] = False
    return s


@nb.njit(inline="always", **_OPTS)
def _fit_window(fits, done, lv, s, g, h, radius, t, slots, he, we, res, res2, det_min, min_cells):
    """Fit the window of `radius` cells centred on (g, h) into slot s of level lv's ring."""
    done[lv, s, h] = True
    ok, a, b, zq, s2, q = _window_fit(t, max(g - radius, 0) % slots, min(g + radius + 1, he) % slots,
                                      max(h - radius, 0), min(h + radius + 1, we), g, h, res, res2, det_min,
                                      min_cells)
    fits[lv, s, h, _A], fits[lv, s, h, _B], fits[lv, s, h, _Z] = a, b, zq
    fits[lv, s, h, _S], fits[lv, s, h, _Q] = (s2 if ok else np.inf), q


@nb.njit(**_OPTS)
def _fit_candidates(fits, tag, done, lv, radius, i, j, t, slots, he, we, res, res2, det_min, min_cells):
    """Fit the candidate windows of cell (i, j) at level lv that its ring does not hold yet."""
    for q2 in range(9):
        g, h = i + (q2 // 3 - 1) * radius, j + (q2 % 3 - 1) * radius
        if 0 <= g < he and 0 <= h < we:
            s = _ring_slot(tag, done, lv, g, radius)
            if not done[lv, s, h]:
                _fit_window(fits, done, lv, s, g, h, radius, t, slots, he, we, res, res2, det_min, min_cells)


@nb.njit(inline="always", **_OPTS)
def _gather(fits, lv, radius, i, j, uc, vc, floor, q_min, w_ok, w_a, w_b, w_s, w_z, he, we, res):
    """The candidates of cell (i, j) at level lv into w_*: the fits of the windows of `radius` centred on it and
    `radius` cells away in the eight directions, with their plane's height at the 3 x 3 centroid (uc, vc);
    returns `floor` lowered to the least residual among them."""
    for q2 in range(9):
        g, h = i + (q2 // 3 - 1) * radius, j + (q2 % 3 - 1) * radius
        w_ok[q2] = False
        if 0 <= g < he and 0 <= h < we:
            s = g % (2 * radius + 1)
            s2 = fits[lv, s, h, _S]
            if s2 < np.inf:
                floor = min(floor, s2)
                fa, fb = fits[lv, s, h, _A], fits[lv, s, h, _B]
                w_a[q2], w_b[q2], w_s[q2] = fa, fb, s2
                w_z[q2] = fits[lv, s, h, _Z] + (fa * (uc - h) + fb * (vc - g)) * res
                w_ok[q2] = fits[lv, s, h, _Q] >= q_min
    return floor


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
    rows_in = 0  # summed-area rows 0..rows_in are in the ring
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
    fits = np.empty((2, 2 * k2 + 1, we, 5))  # rings of window fits: level 0 radius k, level 1 radius 2k
    tag = np.full((2, 2 * k2 + 1), -1, np.int64)
    done = np.zeros((2, 2 * k2 + 1, we), np.bool_)
    w_ok = np.zeros(9, np.bool_)  # the candidates of one cell
    w_a, w_b, w_s, w_z = np.zeros(9), np.zeros(9), np.zeros(9), np.zeros(9)
    det_min = (0.25 * res * res) ** 2
    rms2 = edge_rms * edge_rms
    res2 = res * res
    noise2 = noise * noise
    side = 2 * k + 1  # a window of radius k with every cell known pins the slope with n * var = q_full:
    q_min = min_spread * side * side * res2 * (side * side - 1) / 12.0  # less than this share of it: too sparse
    kink2 = kink * kink
    jc0, jc1 = max(c0 - f0 - k, 0), min(c1 - f0 + k, we)  # the centres of the candidates of cells c0..c1
    fitted = max(r0 - e0 - k, 0) - 1  # radius-k fits of rows ..fitted are made
    counts = np.zeros(r1 - r0, np.int64)
    for ri in range(r1 - r0):
        i = r0 - e0 + ri
        while rows_in < min(i + reach + 1, he):
            _integral_row(t, slots, zr, ref, rows_in)
            rows_in += 1
        while fitted < min(i + k, he - 1):  # the radius-k fits, a row ahead (every refitted cell reads them)
            fitted += 1
            g = fitted
            s = _ring_slot(tag, done, 0, g, k)
            na, nb_ = max(g - reach - k, 0), min(g + reach + k + 1, he)
            for j in range(jc0, jc1):
                if not anywhere:
                    ja, jb = max(j - reach - k, 0), min(j + reach + k + 1, we)
                    if near[nb_, jb] - near[na, jb] - near[nb_, ja] + near[na, ja] == 0:
                        fits[0, s, j, _S] = np.inf  # no cell that reads it is refitted
                        continue
                ok, a, b, zq, s2, q = _window_fit(t, max(g - k, 0) % slots, min(g + k + 1, he) % slots, max(j - k, 0),
                                                  min(j + k + 1, we), g, j, res, res2, det_min, min_cells)
                fits[0, s, j, _S] = s2 if ok else np.inf
                if ok:
                    fits[0, s, j, _A], fits[0, s, j, _B], fits[0, s, j, _Z], fits[0, s, j, _Q] = a, b, zq, q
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
                # floor: the least residual of any window, the noise a window on one facet leaves
                floor = _gather(fits, 0, k, i, j, uc, vc, np.inf, q_min, w_ok, w_a, w_b, w_s, w_z, he, we, res)
                best, a, b = _consensus(w_ok, w_a, w_b, w_s, w_z, zc, kink2 * max(floor, noise2), agree)
                if not best < np.inf:  # no radius-k window qualifies: the radius-2k ones, fitted as cells ask
                    lv = 1
                    _fit_candidates(fits, tag, done, 1, k2, i, j, t, slots, he, we, res, res2, det_min, min_cells)
                    floor = _gather(fits, 1, k2, i, j, uc, vc, floor, q_min, w_ok, w_a, w_b, w_s, w_z, he, we, res)
                    best, a, b = _consensus(w_ok, w_a, w_b, w_s, w_z, zc, kink2 * max(floor, noise2), agree)
                own = fits[0, i % (2 * k + 1), j, _S]  # the residual of the cell's own radius-k window
                if edge_band > 0 and (rms2 < best < np.inf or (not best < np.inf and rms2 < own < np.inf)):
                    # a step edge: in the windows that fit best, or (none fitting) in the cell's own window
                    ok, ea, eb = _band_fit(zr, i, j, k, res, res2, edge_band, det_min, min_cells)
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
