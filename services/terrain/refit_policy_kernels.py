"""Compiled (numba) refit policy of the normals: which cells to refit after a scan, so that a scan refits the
cells it made known and the cells whose plane windows have tilted by more than a bound since they were last
read, instead of every cell whose windows hold a changed cell (a small scan spread over the map changes a cell
in nearly every window, by far less than the noise of a fit).

Each plane window's tilt is accumulated between refits on two lattices of window centres (the radius-k
windows every `k // 2` cells, the radius-2k ones every k cells): a cell that moved by dz at (du, dv) cells from
a window's centre tilts a full window's least-squares plane by dz * (du, dv) / (S * res), S the sum of du^2 over
the window. A newly known cell counts by its miss of the planes of its known neighbours.

It is compiled on first use (cached on disk where the package directory is writable);
``pipeline.warm_up()`` compiles it on a tiny map, so a service pays that at start, not on its first scan.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

_OPTS = {"cache": True, "nogil": True, "fastmath": False}

JUMP = 0.03  # m: a move this large (an edge, not noise) makes every window holding the cell stale
NEW_CELLS = 8  # newly known cells a block of the wide lattice takes before its readers with no normal are refitted


def lattice_shape(shape: tuple[int, int], k: int) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """The shapes of the two tilt lattices of a map of `shape` cells: rows x columns x (the two tilt components)
    for the radius-k windows, and for the radius-2k windows also the count of cells they took on."""
    s0, s1 = lattice_spacing(k)
    return (shape[0] // s0 + 1, shape[1] // s0 + 1, 2), (shape[0] // s1 + 1, shape[1] // s1 + 1, 3)


def lattice_spacing(k: int) -> tuple[int, int]:
    """Cells between the centres of the radius-k windows, and of the radius-2k windows, whose tilt is kept."""
    return max(k // 2, 1), k


@nb.njit(inline="always", **_OPTS)
def _window_sum(radius):
    """The sum of du^2 over the cells of a full window of `radius` (cells^2)."""
    side = 2 * radius + 1
    return side * radius * (radius + 1) * side / 3.0


@nb.njit(**_OPTS)
def _miss(height, fitted, normal, r, c, radius, res):
    """(height of cell (r, c) minus the mean of its neighbours' plane predictions, whether any predicted it):
    the planes of the cells within `radius` of it with a height and a normal."""
    hh, ww = height.shape
    s = 0.0
    n = 0
    for rr in range(max(r - radius, 0), min(r + radius + 1, hh)):
        for cc in range(max(c - radius, 0), min(c + radius + 1, ww)):
            if (rr == r and cc == c) or not math.isfinite(fitted[rr, cc]) or not math.isfinite(normal[rr, cc, 0]):
                continue
            nz = np.float64(normal[rr, cc, 2])
            a, b = -np.float64(normal[rr, cc, 0]) / nz, -np.float64(normal[rr, cc, 1]) / nz
            s += np.float64(fitted[rr, cc]) + (a * (c - cc) + b * (r - rr)) * res
            n += 1
    if n == 0:
        return 0.0, False
    return np.float64(height[r, c]) - s / n, True


@nb.njit(**_OPTS)
def _mark_readers(mark, out, nout, height, normal, level, cr, cc, spacing, offset, want):
    """Mark the known cells that read the window of lattice point (cr, cc) (`spacing` apart) as a candidate
    `offset` cells away in the eight directions or their own: every one (want 0), those whose normal read the
    wide windows (1), those with no normal (2). Returns the new count of `out`."""
    hh, ww = height.shape
    half = spacing // 2
    for dr in range(-1, 2):
        for dc in range(-1, 2):
            r0 = cr * spacing - half - dr * offset
            c0 = cc * spacing - half - dc * offset
            for r in range(max(r0, 0), min(r0 + spacing, hh)):
                for c in range(max(c0, 0), min(c0 + spacing, ww)):
                    if mark[r, c] or not math.isfinite(height[r, c]):
                        continue
                    if (want == 1 and level[r, c] == 0) or (want == 2 and math.isfinite(normal[r, c, 0])):
                        continue
                    mark[r, c] = True
                    out[nout] = r * ww + c
                    nout += 1
    return nout


@nb.njit(**_OPTS)
def _mark_unpinned(mark, out, nout, height, normal, a, b, spacing, reach):
    """Mark the known cells with no normal within `reach` of the block of lattice point (a, b) (the cells whose
    nearest lattice point it is, `spacing` apart). Returns the new count of `out`."""
    hh, ww = height.shape
    r0, c0 = a * spacing - spacing // 2 - reach, b * spacing - spacing // 2 - reach
    for r in range(max(r0, 0), min(r0 + spacing + 2 * reach, hh)):
        for c in range(max(c0, 0), min(c0 + spacing + 2 * reach, ww)):
            if not mark[r, c] and math.isfinite(height[r, c]) and not math.isfinite(normal[r, c, 0]):
                mark[r, c] = True
                out[nout] = r * ww + c
                nout += 1
    return nout


@nb.njit(**_OPTS)
def stale_cells(height, fitted, normal, level, tilt, tilt_wide, moved, k, res, tau):
    """The cells (sorted flat ids) whose normals a scan makes stale, given the cells it moved; updates `fitted`
    (the height each cell's moves are counted from, NaN before its first) and the tilt lattices in place.

    A moved cell's move is its height minus `fitted`, or for a cell not known before, its miss of the planes of
    the cells within 2 (else within k) with a normal (none to predict it, or a move over JUMP: every window holding it is stale). It is added into the
    tilt of the windows whose centres lie within their radius of it. A window whose tilt exceeds `tau` (either
    component, a slope) is stale and starts over: its readers are refitted (radius k: every known cell reading
    it as a candidate; radius 2k: those whose normal read the wide windows or none). Refitted too: the cells
    newly known, and the known cells with no normal within 4k of a block of k x k cells (around a wide lattice
    point) once it has taken NEW_CELLS newly known cells since that last happened (their slopes may now be
    pinned). Moves are counted once per call, from the heights before it.

    Reference: services.terrain.refit_policy_reference:stale_cells"""
    hh, ww = height.shape
    n = moved.size
    k2 = 2 * k
    s0, s1 = max(k // 2, 1), k
    scale0, scale1 = 1.0 / (_window_sum(k) * res), 1.0 / (_window_sum(k2) * res)
    dz = np.zeros(n)
    new = np.zeros(n, np.bool_)
    forced = np.zeros(n, np.bool_)
    for q in range(n):
        r, c = moved[q] // ww, moved[q] % ww
        if math.isfinite(fitted[r, c]):
            dz[q] = np.float64(height[r, c]) - np.float64(fitted[r, c])
        else:
            new[q] = True
            dz[q], ok = _miss(height, fitted, normal, r, c, min(2, k), res)
            if not ok:
                dz[q], ok = _miss(height, fitted, normal, r, c, k, res)
            forced[q] = not ok
        forced[q] = forced[q] or abs(dz[q]) > JUMP
    for q in range(n):
        fitted[moved[q] // ww, moved[q] % ww] = height[moved[q] // ww, moved[q] % ww]
    flag0 = np.zeros(tilt.shape[:2], np.uint8)  # 1 touched, 2 forced
    flag1 = np.zeros(tilt_wide.shape[:2], np.uint8)  # bits: 1 touched, 2 forced, 4 its block took a new cell
    touched0 = np.empty(n * ((2 * k // s0 + 1) ** 2), np.int64)
    touched1 = np.empty(n * ((2 * k2 // s1 + 1) ** 2 + 1), np.int64)
    nt0 = nt1 = 0
    mark = np.zeros((hh, ww), np.bool_)
    out = np.empty(hh * ww, np.int64)
    nout = 0
    for q in range(n):
        r, c = moved[q] // ww, moved[q] % ww
        if new[q]:
            if not mark[r, c]:
                mark[r, c] = True
                out[nout] = moved[q]
                nout += 1
            a, b = (r + s1 // 2) // s1, (c + s1 // 2) // s1
            if flag1[a, b] == 0:
                touched1[nt1] = a * tilt_wide.shape[1] + b
                nt1 += 1
            flag1[a, b] |= 4
            tilt_wide[a, b, 2] += 1.0
        for a in range((max(r - k, 0) + s0 - 1) // s0, min(r + k, hh - 1) // s0 + 1):
            for b in range((max(c - k, 0) + s0 - 1) // s0, min(c + k, ww - 1) // s0 + 1):
                if flag0[a, b] == 0:
                    touched0[nt0] = a * tilt.shape[1] + b
                    nt0 += 1
                    flag0[a, b] = 1
                if forced[q]:
                    flag0[a, b] = 2
                tilt[a, b, 0] += dz[q] * (c - b * s0) * scale0
                tilt[a, b, 1] += dz[q] * (r - a * s0) * scale0
        for a in range((max(r - k2, 0) + s1 - 1) // s1, min(r + k2, hh - 1) // s1 + 1):
            for b in range((max(c - k2, 0) + s1 - 1) // s1, min(c + k2, ww - 1) // s1 + 1):
                if flag1[a, b] == 0:
                    touched1[nt1] = a * tilt_wide.shape[1] + b
                    nt1 += 1
                flag1[a, b] |= 1 | (2 if forced[q] else 0)
                tilt_wide[a, b, 0] += dz[q] * (c - b * s1) * scale1
                tilt_wide[a, b, 1] += dz[q] * (r - a * s1) * scale1
    for t in range(nt0):
        a, b = touched0[t] // tilt.shape[1], touched0[t] % tilt.shape[1]
        if flag0[a, b] == 2 or abs(tilt[a, b, 0]) > tau or abs(tilt[a, b, 1]) > tau:
            tilt[a, b, 0] = tilt[a, b, 1] = 0.0
            nout = _mark_readers(mark, out, nout, height, normal, level, a, b, s0, k, 0)
    for t in range(nt1):
        a, b = touched1[t] // tilt_wide.shape[1], touched1[t] % tilt_wide.shape[1]
        if flag1[a, b] & 2 or abs(tilt_wide[a, b, 0]) > tau or abs(tilt_wide[a, b, 1]) > tau:
            tilt_wide[a, b, 0] = tilt_wide[a, b, 1] = 0.0
            nout = _mark_readers(mark, out, nout, height, normal, level, a, b, s1, k2, 1)
        if tilt_wide[a, b, 2] >= NEW_CELLS:
            tilt_wide[a, b, 2] = 0.0
            nout = _mark_unpinned(mark, out, nout, height, normal, a, b, s1, 2 * k2)
    return np.sort(out[:nout])
