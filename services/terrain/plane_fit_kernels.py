"""Compiled (numba) least-squares plane fits over grid cells: summed-area tables of the cells' moments,
streamed a row at a time, and the plane through the cells of a box of them (or of any cells whose moments are
summed); normal_kernels builds the facet-seeking normals from these.

They are compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles them all on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}


@nb.njit(inline="always", **_OPTS)
def _add_cell(n, su, sv, suu, suv, svv, sz, szu, szv, szz, fu, fv, zz):
    """The moments (1, u, v, uu, uv, vv, z, zu, zv, zz) with one more cell, at column fu, row fv, height zz."""
    return (n + 1.0, su + fu, sv + fv, suu + fu * fu, suv + fu * fv, svv + fv * fv, sz + zz, szu + zz * fu,
            szv + zz * fv, szz + zz * zz)


@nb.njit(inline="always", **_OPTS)
def moment_row(t, slots, zr, ref, i):
    """Row i + 1 of the summed-area tables of the window moments (1, u, v, uu, uv, vv, z, zu, zv, zz), written
    into ring slot (i + 1) % slots from slot i % slots: the tables are streamed a row at a time through a ring of
    the rows the windows being fitted span, instead of held for the whole box.

    Reference: services.terrain.normal_reference:moment_tables"""
    we = zr.shape[1]
    src, dst = i % slots, (i + 1) % slots
    fi = np.float64(i)
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = 0.0
    for j in range(we):
        if math.isfinite(zr[i, j]):
            fj = np.float64(j)
            zz = np.float64(zr[i, j]) - ref
            a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = _add_cell(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, fj, fi, zz)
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
def box_sum(t, q, ia, ib, ja, jb):
    """Moment q summed over ring rows ia..ib and columns ja..jb of the summed-area tables t.

    Reference: services.terrain.normal_reference:box_sums"""
    return t[ib, jb, q] - t[ia, jb, q] - t[ib, ja, q] + t[ia, ja, q]


@nb.njit(inline="always", **_OPTS)
def solve_plane(n, su, sv, suu, suv, svv, sz, szu, szv, szz, qi, qj, res, res2, det_min, min_cells):
    """(ok, a, b, z, s2, q) of the least-squares plane z = a x + b y + c through cells given by their moments
    (n and the sums of u, v, uu, uv, vv, z, zu, zv, zz; u, v column and row in cells, z about a reference): z its
    height at cell (qi, qj), s2 the residual variance per cell (m^2, n - 3 degrees of freedom), q = n * the
    smallest eigenvalue of the cells' xy covariance (m^2): the noise variance over q is the variance of the
    fitted slope in its worst direction.

    Reference: services.terrain.normal_reference:solve_plane"""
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
def window_fit(t, sa, sb, ja, jb, qi, qj, res, res2, det_min, min_cells):
    """solve_plane over the known cells of the summed-area box of ring rows sa..sb and columns ja..jb.

    Reference: services.terrain.normal_reference:window_fit"""
    n = box_sum(t, 0, sa, sb, ja, jb)
    if n < min_cells:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    return solve_plane(n, box_sum(t, 1, sa, sb, ja, jb), box_sum(t, 2, sa, sb, ja, jb), box_sum(t, 3, sa, sb, ja, jb),
                  box_sum(t, 4, sa, sb, ja, jb), box_sum(t, 5, sa, sb, ja, jb), box_sum(t, 6, sa, sb, ja, jb),
                  box_sum(t, 7, sa, sb, ja, jb), box_sum(t, 8, sa, sb, ja, jb), box_sum(t, 9, sa, sb, ja, jb), qi, qj, res,
                  res2, det_min, min_cells)


@nb.njit(**_OPTS)
def band_fit(zr, i, j, k, res, res2, band, det_min, min_cells):
    """(ok, a, b): solve_plane over the cells of cell (i, j)'s radius-k window within `band` of its height.

    Reference: services.terrain.normal_reference:band_fit"""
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
            n, su, sv, suu, suv, svv, sz, szu, szv, szz = _add_cell(n, su, sv, suu, suv, svv, sz, szu, szv, szz, fu,
                                                                    fv, zz)
    ok, a, b, _, _, _ = solve_plane(n, su, sv, suu, suv, svv, sz, szu, szv, szz, 0.0, 0.0, res, res2, det_min, min_cells)
    return ok, a, b
