"""A plain numpy specification of normal_kernels.plane_normals, which tests hold the compiled kernel equal to.

It computes every window fit of the box from whole-box summed-area tables and decides each cell with array
operations over all cells at once; the kernel streams the tables a row at a time, fits only the windows a
refitted cell reads and refits the groups of changed cells in boxes of their own.
"""
from __future__ import annotations

import numpy as np


def moment_tables(zr: np.ndarray, ref: float) -> np.ndarray:
    """(10, H + 1, W + 1) summed-area tables of the moments (1, u, v, uu, uv, vv, z, zu, zv, zz) of the known
    cells of zr (u, v their column and row, z their height about ref)."""
    zr = np.asarray(zr, np.float64)
    known = np.isfinite(zr)
    he, we = zr.shape
    v, u = np.mgrid[0:he, 0:we].astype(np.float64)
    z = np.where(known, zr - ref, 0.0)
    one = known.astype(np.float64)
    moments = np.array([one, one * u, one * v, one * u * u, one * u * v, one * v * v, z, z * u, z * v, z * z])
    sat = np.zeros((10, he + 1, we + 1))
    sat[:, 1:, 1:] = moments.cumsum(axis=2).cumsum(axis=1)
    return sat


def box_sums(sat: np.ndarray, g: np.ndarray, h: np.ndarray, radius: int) -> np.ndarray:
    """(10, ...) moment sums over the windows of `radius` centred on cells (g, h), clipped to the box."""
    he, we = sat.shape[1] - 1, sat.shape[2] - 1
    ia, ib = np.clip(g - radius, 0, he), np.clip(g + radius + 1, 0, he)
    ja, jb = np.clip(h - radius, 0, we), np.clip(h + radius + 1, 0, we)
    return sat[:, ib, jb] - sat[:, ia, jb] - sat[:, ib, ja] + sat[:, ia, ja]


def solve_plane(m: np.ndarray, qi: np.ndarray, qj: np.ndarray, res: float, min_cells: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ok, a, b, z, s2, q) of the least-squares planes through cells given by their moments m (10, ...)."""
    n, su, sv, suu, suv, svv, sz, szu, szv, szz = m
    res2 = res * res
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / n
        mu, mv, mz = su * inv, sv * inv, sz * inv
        cxx = (suu * inv - mu * mu) * res2
        cxy = (suv * inv - mu * mv) * res2
        cyy = (svv * inv - mv * mv) * res2
        det = cxx * cyy - cxy * cxy
        ok = (n >= min_cells) & (det > (0.25 * res2) ** 2)
        cxz = (szu * inv - mu * mz) * res
        cyz = (szv * inv - mv * mz) * res
        a = (cyy * cxz - cxy * cyz) / det
        b = (cxx * cyz - cxy * cxz) / det
        resid = np.maximum((szz * inv - mz * mz) - a * cxz - b * cyz, 0.0)
        half = 0.5 * (cxx + cyy)
        lam = half - np.sqrt(np.maximum(half * half - det, 0.0))
        zq = mz + (a * (qj - mu) + b * (qi - mv)) * res
        s2 = resid * n / np.maximum(n - 3.0, 1.0)
    return ok, a, b, zq, np.where(ok, s2, np.inf), n * lam


def _consensus(sat: np.ndarray, i: np.ndarray, j: np.ndarray, radius: int, res: float, min_cells: int,
               q_min: float, zc: np.ndarray, uc: np.ndarray, vc: np.ndarray, floor: np.ndarray, kink2: float,
               noise2: float, agree: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(floor, residual, a, b) of cells (i, j) from their nine candidate windows of `radius` (see plane_normals)."""
    he, we = sat.shape[1] - 1, sat.shape[2] - 1
    cand = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            g, h = i + dr * radius, j + dc * radius
            inside = (g >= 0) & (g < he) & (h >= 0) & (h < we)
            ok, a, b, zq, s2, q = window_fit(sat, g, h, radius, res, min_cells)
            s2 = np.where(inside, s2, np.inf)
            floor = np.minimum(floor, s2)
            cand.append((g, h, np.where(q >= q_min, s2, np.inf), a, b, zq))
    s2_max = kink2 * np.maximum(floor, noise2)
    scores = []
    best = np.full(i.shape, np.inf)
    for g, h, s2, a, b, zq in cand:
        with np.errstate(invalid="ignore"):
            miss = zc - (zq + (a * (uc - h) + b * (vc - g)) * res)
            score = np.where((s2 < np.inf) & (s2 <= s2_max), s2 + miss * miss, np.inf)
        scores.append(score)
        best = np.minimum(best, score)
    sw, sa, sb, sr = (np.zeros(i.shape) for _ in range(4))
    for (_, _, s2, a, b, _), score in zip(cand, scores):
        use = score <= agree * best
        with np.errstate(divide="ignore", invalid="ignore"):
            wq = 1.0 / np.maximum(score, 1e-12)
            sw += np.where(use, wq, 0.0)
            sa += np.where(use, wq * a, 0.0)
            sb += np.where(use, wq * b, 0.0)
            sr += np.where(use, wq * s2, 0.0)
    found = best < np.inf
    with np.errstate(divide="ignore", invalid="ignore"):
        return floor, np.where(found, sr / sw, np.inf), np.where(found, sa / sw, 0.0), np.where(found, sb / sw, 0.0)


def window_fit(sat: np.ndarray, g: np.ndarray, h: np.ndarray, radius: int, res: float, min_cells: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """solve_plane over the windows of `radius` centred on cells (g, h)."""
    return solve_plane(box_sums(sat, g, h, radius), g, h, res, min_cells)


def band_fit(zr: np.ndarray, i: int, j: int, k: int, res: float, band: float, min_cells: int
             ) -> tuple[bool, float, float]:
    """(ok, a, b) of the plane through the cells of (i, j)'s radius-k window within `band` of its height."""
    he, we = zr.shape
    rows, cols = np.mgrid[max(i - k, 0):min(i + k + 1, he), max(j - k, 0):min(j + k + 1, we)]
    dz = zr[rows, cols] - zr[i, j]
    sel = np.isfinite(dz) & (np.abs(dz) <= band)
    fu, fv, zz = (cols[sel] - j).astype(float), (rows[sel] - i).astype(float), dz[sel]
    m = np.array([[sel.sum()], [fu.sum()], [fv.sum()], [(fu * fu).sum()], [(fu * fv).sum()], [(fv * fv).sum()],
                  [zz.sum()], [(zz * fu).sum()], [(zz * fv).sum()], [(zz * zz).sum()]], float)
    ok, a, b, _, _, _ = solve_plane(m, np.zeros(1), np.zeros(1), res, min_cells)
    return (True, float(a[0]), float(b[0])) if ok[0] else (False, 0.0, 0.0)


def _box_count(marks: np.ndarray, radius: int) -> np.ndarray:
    """Per cell, how many marked cells lie within `radius` (Chebyshev) of it."""
    sat = np.zeros((marks.shape[0] + 1, marks.shape[1] + 1))
    sat[1:, 1:] = marks.cumsum(axis=1).cumsum(axis=0)
    he, we = marks.shape
    g, h = np.mgrid[0:he, 0:we]
    return box_sums(sat[None], g, h, radius)[0]


def plane_normals(height: np.ndarray, normal: np.ndarray, level: np.ndarray, cell_version: np.ndarray,
                  tile_versions: np.ndarray, tile_size: int, version: int, r0: int, r1: int, c0: int, c1: int,
                  k: int, res: float, min_cells: int, edge_band: float, edge_rms: float, tol: float,
                  changed: np.ndarray, noise: float, min_spread: float, kink: float, agree: float) -> int:
    """normal_kernels.plane_normals: the same arguments, the same writes into normal, level, cell_version and
    tile_versions, the same count of moved normals."""
    hh, ww = height.shape
    k2, reach = 2 * k, 4 * k
    e0, e1, f0, f1 = max(r0 - reach, 0), min(r1 + reach, hh), max(c0 - reach, 0), min(c1 + reach, ww)
    zr = height[e0:e1, f0:f1].astype(np.float64)
    known = np.isfinite(zr)
    if not known.any():
        return 0
    ref = zr[known][0]
    he, we = zr.shape
    sat = moment_tables(zr, ref)
    target = np.zeros((he, we), bool)
    target[r0 - e0:r1 - e0, c0 - f0:c1 - f0] = True
    if changed.size:
        marks = np.zeros((he, we))
        rr, cc = changed // ww - e0, changed % ww - f0
        inside = (rr >= 0) & (rr < he) & (cc >= 0) & (cc < we)
        np.add.at(marks, (rr[inside], cc[inside]), 1.0)
        lv_box = level[e0:e1, f0:f1]
        target &= (_box_count(marks, k2) > 0) | ((_box_count(marks, reach) > 0) & (lv_box != 0))
    i, j = np.nonzero(target & known)
    three = box_sums(sat, i, j, 1)
    zc, uc, vc = three[6] / three[0], three[1] / three[0], three[2] / three[0]
    side = 2 * k + 1
    q_min = min_spread * side * side * res * res * (side * side - 1) / 12.0
    args = (res, min_cells, q_min, zc, uc, vc)
    floor, best, a, b = _consensus(sat, i, j, k, *args, np.full(i.shape, np.inf), kink * kink, noise * noise, agree)
    wide = ~(best < np.inf)
    if wide.any():
        _, best_w, a_w, b_w = _consensus(sat, i[wide], j[wide], k2, res, min_cells, q_min, zc[wide], uc[wide],
                                         vc[wide], floor[wide], kink * kink, noise * noise, agree)
        best[wide], a[wide], b[wide] = best_w, a_w, b_w
    own = window_fit(sat, i, j, k, res, min_cells)[4]
    rms2 = edge_rms * edge_rms
    if edge_band > 0:
        edge = ((rms2 < best) & (best < np.inf)) | (~(best < np.inf) & (rms2 < own) & (own < np.inf))
        for q in np.flatnonzero(edge):
            ok, ea, eb = band_fit(zr, int(i[q]), int(j[q]), k, res, edge_band, min_cells)
            if ok:
                best[q], a[q], b[q] = 0.0, ea, eb
    found = best < np.inf
    inv = 1.0 / np.sqrt(a * a + b * b + 1.0)
    new = np.where(found[:, None], np.column_stack([-a * inv, -b * inv, inv]), np.nan)
    ti, tj = np.nonzero(target & ~known)
    rows = np.concatenate([i, ti]) + e0
    cols = np.concatenate([j, tj]) + f0
    new = np.concatenate([new, np.full((ti.size, 3), np.nan)])
    old = normal[rows, cols].astype(np.float64)
    with np.errstate(invalid="ignore"):
        moved = (np.isfinite(new[:, 0]) != np.isfinite(old[:, 0])) | (
            np.isfinite(new[:, 0]) & ((np.abs(new[:, 0] - old[:, 0]) > tol) | (np.abs(new[:, 1] - old[:, 1]) > tol)))
    level[rows, cols] = np.concatenate([wide.astype(np.uint8), np.zeros(ti.size, np.uint8)])
    normal[rows, cols] = new
    cell_version[rows[moved], cols[moved]] = version
    tile_versions[rows[moved] // tile_size, cols[moved] // tile_size] = version
    return int(moved.sum())
