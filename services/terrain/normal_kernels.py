"""Compiled (numba) plane-fit normals: per cell, the best-fitting of the plane windows around it, from
summed-area tables of the window moments streamed a row at a time, over boxes around the groups of cells that
changed.

They are compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles them all on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from services.terrain.plane_fit_kernels import band_fit, box_sum, moment_row, window_fit

_OPTS = {"cache": True, "nogil": True, "fastmath": False}


_A, _B, _Z, _S, _SQ = 0, 1, 2, 3, 4  # fields of a ring of window fits (_S inf: no fit; _SQ: _S, or inf when
# the window's cells spread too little to pin its slope)


@nb.njit(inline="always", **_OPTS)
def _keep_fit(fits, lv, s, p, ok, a, b, zq, s2, q, q_min):
    """Store one window fit at slot s, padded column p of level lv's ring (zeros and inf when there is none)."""
    if ok:
        fits[lv, _A, s, p], fits[lv, _B, s, p], fits[lv, _Z, s, p] = a, b, zq
        fits[lv, _S, s, p], fits[lv, _SQ, s, p] = s2, (s2 if q >= q_min else np.inf)
    else:
        fits[lv, _A, s, p] = fits[lv, _B, s, p] = fits[lv, _Z, s, p] = 0.0
        fits[lv, _S, s, p] = fits[lv, _SQ, s, p] = np.inf


@nb.njit(inline="always", **_OPTS)
def _candidate(fits, lv, s, p, g, h, uc, vc, zc, res):
    """(residual, a, b, score) of the window fit at slot s, padded column p of level lv's ring, centred on row g,
    column h: its score is the residual plus the square of its plane's miss of height zc at (uc, vc)."""
    s2 = fits[lv, _SQ, s, p]
    fa, fb = fits[lv, _A, s, p], fits[lv, _B, s, p]
    miss = zc - (fits[lv, _Z, s, p] + (fa * (uc - h) + fb * (vc - g)) * res)
    return s2, fa, fb, s2 + miss * miss


@nb.njit(inline="always", **_OPTS)
def _consensus(fits, lv, sa, sb, sc, i, j, radius, pad, uc, vc, zc, floor, kink2, noise2, agree, res):
    """(floor, residual, a, b) of cell (i, j) at level lv: its candidates are the windows of `radius` centred on
    it and `radius` cells away in the eight directions, in ring slots sa, sb, sc (rows i - radius, i,
    i + radius; a ring's empty slot where a row is off the box) and padded columns. `floor` is lowered to the
    least residual among them; a candidate qualifies with a residual within kink2 * max(floor, noise2) and a
    slope its cells pin, and is scored by that residual plus the square of its plane's miss of the 3 x 3 mean
    height zc at their centroid (uc, vc); the result is the mean slope of those scoring within `agree` times
    the best (inverse score weights; residual inf when none qualifies)."""
    for dr in range(3):
        s = sa if dr == 0 else (sb if dr == 1 else sc)
        for dc in range(3):
            floor = min(floor, fits[lv, _S, s, pad + j + (dc - 1) * radius])
    s2_max = kink2 * max(floor, noise2)
    best = np.inf
    for dr in range(3):
        s = sa if dr == 0 else (sb if dr == 1 else sc)
        g = np.float64(i + (dr - 1) * radius)
        for dc in range(3):
            h = j + (dc - 1) * radius
            s2, _, _, score = _candidate(fits, lv, s, pad + h, g, h, uc, vc, zc, res)
            best = min(best, score if s2 <= s2_max and s2 < np.inf else np.inf)
    if not best < np.inf:
        return floor, np.inf, 0.0, 0.0
    sw = sa_ = sb_ = sr = 0.0
    for dr in range(3):
        s = sa if dr == 0 else (sb if dr == 1 else sc)
        g = np.float64(i + (dr - 1) * radius)
        for dc in range(3):
            h = j + (dc - 1) * radius
            s2, fa, fb, score = _candidate(fits, lv, s, pad + h, g, h, uc, vc, zc, res)
            if s2 <= s2_max and s2 < np.inf and score <= agree * best:
                wq = 1.0 / max(score, 1e-12)
                sw += wq
                sa_ += wq * fa
                sb_ += wq * fb
                sr += wq * s2
    return floor, sr / sw, sa_ / sw, sb_ / sw


@nb.njit(inline="always", **_OPTS)
def _ring_slot(tag, done, lv, g, radius, he, empty):
    """The slot of row g in level lv's ring of window fits, which holds the 2 * radius + 1 rows of window centres
    that the candidates of one row of cells span (`empty`, all inf, for a row off the box; a slot taken over
    from an older row forgets its fits)."""
    if g < 0 or g >= he:
        return empty
    s = g % (2 * radius + 1)
    if tag[lv, s] != g:
        tag[lv, s] = g
        done[lv, s, :] = False
    return s


@nb.njit(**_OPTS)
def _fit_candidates(fits, tag, done, lv, radius, i, j, pad, t, slots, he, we, res, res2, det_min, min_cells, q_min,
                    empty):
    """Fit the candidate windows of cell (i, j) at level lv that its ring does not hold yet."""
    for dr in range(3):
        g = i + (dr - 1) * radius
        s = _ring_slot(tag, done, lv, g, radius, he, empty)
        if s == empty:
            continue
        for dc in range(3):
            h = j + (dc - 1) * radius
            if 0 <= h < we and not done[lv, s, h]:
                done[lv, s, h] = True
                ok, a, b, zq, s2, q = window_fit(t, max(g - radius, 0) % slots, min(g + radius + 1, he) % slots,
                                                  max(h - radius, 0), min(h + radius + 1, we), g, h, res, res2,
                                                  det_min, min_cells)
                _keep_fit(fits, lv, s, pad + h, ok, a, b, zq, s2, q, q_min)


_SKIP, _UNKNOWN, _REFIT = 0, 1, 2  # what the refit of a box does with a cell


@nb.njit(**_OPTS)
def _refit_row(i, zr, t, fits, tag, done, visit, normal, level, cell_version, tile_versions, tile_size, tile_col, version,
               e0, f0, c0, c1, he, we, k, k2, slots, pad, empty, n0, res, res2, det_min, min_cells, q_min, kink2,
               noise2, agree, edge_band, rms2, tol):
    """Refit the cells of row i of the box that `visit` marks; returns how many normals moved."""
    cnt = 0
    la, lb = (i - 1 if i > 0 else 0) % slots, min(i + 2, he) % slots
    s0a, s0b, s0c = (i - k) % n0 if i >= k else empty, i % n0, (i + k) % n0 if i + k < he else empty
    r = e0 + i
    tile_row = r // tile_size
    for j in range(c0 - f0, c1 - f0):
        what = visit[i, j]
        if what == _SKIP:
            continue
        c = f0 + j
        lv = 0
        if what == _UNKNOWN:
            nx = ny = nz = np.nan
        else:
            # the 3 x 3 cells around the cell: a candidate plane must pass through their mean height
            lja, ljb = max(j - 1, 0), min(j + 2, we)
            inv3 = 1.0 / box_sum(t, 0, la, lb, lja, ljb)
            zc = box_sum(t, 6, la, lb, lja, ljb) * inv3
            uc, vc = box_sum(t, 1, la, lb, lja, ljb) * inv3, box_sum(t, 2, la, lb, lja, ljb) * inv3
            # floor: the least residual of any window, the noise a window on one facet leaves
            floor, best, a, b = _consensus(fits, 0, s0a, s0b, s0c, i, j, k, pad, uc, vc, zc, np.inf, kink2,
                                           noise2, agree, res)
            if not best < np.inf:  # no radius-k window qualifies: the radius-2k ones, fitted as cells ask
                lv = 1
                _fit_candidates(fits, tag, done, 1, k2, i, j, pad, t, slots, he, we, res, res2, det_min,
                                min_cells, q_min, empty)
                s1a = (i - k2) % empty if i >= k2 else empty
                s1c = (i + k2) % empty if i + k2 < he else empty
                floor, best, a, b = _consensus(fits, 1, s1a, i % empty, s1c, i, j, k2, pad, uc, vc, zc, floor,
                                               kink2, noise2, agree, res)
            own_s2 = fits[0, _S, s0b, pad + j]  # the residual of the cell's own radius-k window
            if edge_band > 0 and (rms2 < best < np.inf or (not best < np.inf and rms2 < own_s2 < np.inf)):
                # a step edge: in the windows that fit best, or (none fitting) in the cell's own window
                ok, ea, eb = band_fit(zr, i, j, k, res, res2, edge_band, det_min, min_cells)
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
            tile_versions[tile_row, tile_col[c - c0]] = version
            cnt += 1
    return cnt


@nb.njit(**_OPTS)
def _refit_box(height, normal, level, cell_version, tile_versions, tile_size, version, r0, r1, c0, c1, k, res,
               min_cells, edge_band, edge_rms, tol, changed, noise, min_spread, kink, agree):
    """plane_normals over the box of cells [r0, r1) x [c0, c1) and the changed cells given (all when none)."""
    hh, ww = height.shape
    k2 = 2 * k
    reach = 2 * k2
    e0, e1 = max(r0 - reach, 0), min(r1 + reach, hh)
    f0, f1 = max(c0 - reach, 0), min(c1 + reach, ww)
    zr = height[e0:e1, f0:f1]
    he, we = zr.shape
    ref = _first_known(zr)  # moments about it keep their precision
    if not math.isfinite(ref):
        return 0
    visit = _visits(zr, level, changed, e0, f0, r0 - e0, r1 - e0, c0 - f0, c1 - f0, k2, reach, ww)
    need = _read_by_refit(visit, r0 - e0, r1 - e0, c0 - f0, c1 - f0, k)
    slots = 2 * reach + 2
    t = np.zeros((slots, we + 1, 10))
    rows_in = 0  # summed-area rows 0..rows_in are in the ring
    pad = k2  # columns either side of the rings of fits, inf: windows off the box
    empty = 2 * k2 + 1  # the ring slot of rows off the box
    fits = np.zeros((2, 5, empty + 1, we + 2 * pad))  # level 0: windows of radius k, level 1: radius 2k
    fits[:, _S] = np.inf
    fits[:, _SQ] = np.inf
    tag = np.full((2, empty), -1, np.int64)
    done = np.zeros((2, empty, we), np.bool_)
    det_min = (0.25 * res * res) ** 2
    rms2 = edge_rms * edge_rms
    res2 = res * res
    noise2 = noise * noise
    side = 2 * k + 1  # a window of radius k with every cell known pins the slope with n * var = q_full:
    q_min = min_spread * side * side * res2 * (side * side - 1) / 12.0  # less than this share of it: too sparse
    kink2 = kink * kink
    jc0, jc1 = max(c0 - f0 - k, 0), min(c1 - f0 + k, we)  # the centres of the candidates of cells c0..c1
    fitted = max(r0 - e0 - k, 0) - 1  # radius-k fits of rows ..fitted are made
    tile_col = np.empty(c1 - c0, np.int64)
    for j in range(c1 - c0):
        tile_col[j] = (c0 + j) // tile_size
    n0 = 2 * k + 1  # the slots of level 0's ring
    cnt = 0
    for ri in range(r1 - r0):
        i = r0 - e0 + ri
        while rows_in < min(i + reach + 1, he):
            moment_row(t, slots, zr, ref, rows_in)
            rows_in += 1
        while fitted < min(i + k, he - 1):  # the radius-k fits a refitted cell reads, a row ahead
            fitted += 1
            g = fitted
            s = _ring_slot(tag, done, 0, g, k, he, empty)
            sa, sb = max(g - k, 0) % slots, min(g + k + 1, he) % slots
            for j in range(jc0, jc1):
                if need[g, j]:  # a fit no refitted cell reads is neither made nor read
                    ok, fa, fb, zq, s2, q = window_fit(t, sa, sb, max(j - k, 0), min(j + k + 1, we), g, j, res,
                                                        res2, det_min, min_cells)
                    _keep_fit(fits, 0, s, pad + j, ok, fa, fb, zq, s2, q, q_min)
        cnt += _refit_row(i, zr, t, fits, tag, done, visit, normal, level, cell_version, tile_versions, tile_size,
                          tile_col, version, e0, f0, c0, c1, he, we, k, k2, slots, pad, empty, n0, res, res2, det_min,
                          min_cells, q_min, kink2, noise2, agree, edge_band, rms2, tol)
    return cnt


@nb.njit(**_OPTS)
def _first_known(zr):
    """The first known height of zr in row order (NaN when none is)."""
    for i in range(zr.shape[0]):
        for j in range(zr.shape[1]):
            if math.isfinite(zr[i, j]):
                return np.float64(zr[i, j])
    return np.nan


@nb.njit(**_OPTS)
def _visits(zr, level, changed, e0, f0, i0, i1, j0, j1, k2, reach, ww):
    """Per cell of the box zr (at e0, f0 in the map): _REFIT or _UNKNOWN where rows i0..i1, columns j0..j1 hold
    a cell a changed cell lies within 2k of, or within 4k of unless its level is 0 (all when none is given),
    and _SKIP elsewhere."""
    he, we = zr.shape
    visit = np.zeros((he, we), np.uint8)
    anywhere = changed.size == 0
    near = np.zeros((1, 1), np.int32)
    if not anywhere:
        near = np.zeros((he + 1, we + 1), np.int32)  # summed-area table of the changed cells
        for q in range(changed.size):
            rr, cc = changed[q] // ww - e0, changed[q] % ww - f0
            if 0 <= rr < he and 0 <= cc < we:
                near[rr + 1, cc + 1] += 1
        for i in range(he):
            acc = 0
            for j in range(we):
                acc += near[i + 1, j + 1]
                near[i + 1, j + 1] = near[i, j + 1] + acc
    for i in range(i0, i1):
        ia4, ib4 = max(i - reach, 0), min(i + reach + 1, he)
        ia2, ib2 = max(i - k2, 0), min(i + k2 + 1, he)
        for j in range(j0, j1):
            if not anywhere:
                ja, jb = max(j - k2, 0), min(j + k2 + 1, we)
                if near[ib2, jb] - near[ia2, jb] - near[ib2, ja] + near[ia2, ja] == 0:
                    if level[e0 + i, f0 + j] == 0:
                        continue
                    ja, jb = max(j - reach, 0), min(j + reach + 1, we)
                    if near[ib4, jb] - near[ia4, jb] - near[ib4, ja] + near[ia4, ja] == 0:
                        continue
            visit[i, j] = _REFIT if math.isfinite(zr[i, j]) else _UNKNOWN
    return visit


@nb.njit(**_OPTS)
def _read_by_refit(visit, i0, i1, j0, j1, k):
    """Per cell of the box: whether a refitted cell (in rows i0..i1, columns j0..j1) has the radius-k window
    centred on it among its candidates, i.e. lies 0 or k cells from it in each axis: marked a row, then a column
    at a time (two passes over the box instead of nine scattered writes per refitted cell)."""
    he, we = visit.shape
    across = np.zeros((he + 2 * k, we), np.bool_)  # row i + k: a refitted cell in row i at the column or k aside
    for i in range(i0, i1):
        for h in range(we):
            a = visit[i, h] == _REFIT
            if h >= k:
                a = a | (visit[i, h - k] == _REFIT)
            if h + k < we:
                a = a | (visit[i, h + k] == _REFIT)
            across[i + k, h] = a
    need = np.empty((he, we), np.bool_)
    for g in range(he):
        for h in range(we):
            need[g, h] = across[g, h] | across[g + k, h] | across[g + 2 * k, h]
    return need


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
    component) are stamped with `version`; returns how many. The changed cells are refitted in groups, each in
    a box around it (groups lie more than twice a refit's reach apart).

    Reference: services.terrain.normal_reference:plane_normals"""
    if changed.size == 0:
        return _refit_box(height, normal, level, cell_version, tile_versions, tile_size, version, r0, r1, c0, c1,
                          k, res, min_cells, edge_band, edge_rms, tol, changed, noise, min_spread, kink, agree)
    hh, ww = height.shape
    reach = 4 * k
    group, groups = _groups(changed, hh, ww, 2 * reach)
    cnt = 0
    for q in range(groups):
        members = changed[group == q]
        g0, g1, h0, h1 = hh, -1, ww, -1
        for m in members:
            g0, g1, h0, h1 = min(g0, m // ww), max(g1, m // ww), min(h0, m % ww), max(h1, m % ww)
        b0, b1 = max(g0 - reach, r0), min(g1 + reach + 1, r1)
        d0, d1 = max(h0 - reach, c0), min(h1 + reach + 1, c1)
        if b0 < b1 and d0 < d1:
            cnt += _refit_box(height, normal, level, cell_version, tile_versions, tile_size, version, b0, b1, d0,
                              d1, k, res, min_cells, edge_band, edge_rms, tol, members, noise, min_spread, kink,
                              agree)
    return cnt


@nb.njit(**_OPTS)
def _groups(changed, hh, ww, gap):
    """(group of each changed cell, how many groups): cells in blocks of `gap` cells that touch (8-neighbours)
    share a group, so cells of different groups lie more than `gap` apart and their refits touch no common cell
    when gap is twice the farthest a refit reaches."""
    bh, bw = hh // gap + 1, ww // gap + 1
    block = np.full((bh, bw), -2, np.int64)  # -2: no changed cell, -1: not labelled yet, else its group
    for m in changed:
        block[(m // ww) // gap, (m % ww) // gap] = -1
    stack = np.empty(bh * bw, np.int64)
    groups = 0
    for start in range(bh * bw):
        if block[start // bw, start % bw] != -1:
            continue
        block[start // bw, start % bw] = groups
        top = 0
        stack[0] = start
        while top >= 0:
            cur = stack[top]
            top -= 1
            u, v = cur // bw, cur % bw
            for du in range(-1, 2):
                for dv in range(-1, 2):
                    x, y = u + du, v + dv
                    if 0 <= x < bh and 0 <= y < bw and block[x, y] == -1:
                        block[x, y] = groups
                        top += 1
                        stack[top] = x * bw + y
        groups += 1
    group = np.empty(changed.size, np.int64)
    for q in range(changed.size):
        group[q] = block[(changed[q] // ww) // gap, (changed[q] % ww) // gap]
    return group, groups
