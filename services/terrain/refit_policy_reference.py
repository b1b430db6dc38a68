"""A plain numpy specification of refit_policy_kernels.stale_cells, which tests hold the compiled kernel equal to.

It computes every moved cell's move at once, adds them into the tilt lattices with one unbuffered add per
lattice and marks the readers of the stale windows with array slices; the kernel walks the cells one by one.
"""
from __future__ import annotations

import numpy as np

from services.terrain.refit_policy_kernels import JUMP, NEW_CELLS, lattice_spacing


def _moves(height: np.ndarray, fitted: np.ndarray, normal: np.ndarray, rows: np.ndarray, cols: np.ndarray,
           radius: int, res: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(move, new, forced) of the moved cells: height minus fitted, or for a cell not counted before its miss of
    its neighbours' plane predictions (forced: none predicts it)."""
    hh, ww = height.shape
    h = height[rows, cols].astype(np.float64)
    f = fitted[rows, cols].astype(np.float64)
    new = ~np.isfinite(f)
    s, n = np.zeros(rows.size), np.zeros(rows.size)
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            rr, cc = rows + dr, cols + dc
            inside = (rr >= 0) & (rr < hh) & (cc >= 0) & (cc < ww) & ((dr != 0) | (dc != 0))
            rr, cc = np.where(inside, rr, 0), np.where(inside, cc, 0)
            nb = normal[rr, cc].astype(np.float64)
            use = inside & np.isfinite(fitted[rr, cc]) & np.isfinite(nb[:, 0])
            with np.errstate(invalid="ignore", divide="ignore"):
                pred = fitted[rr, cc] + ((-nb[:, 0] / nb[:, 2]) * -dc + (-nb[:, 1] / nb[:, 2]) * -dr) * res
            s += np.where(use, pred, 0.0)
            n += use
    with np.errstate(invalid="ignore", divide="ignore"):
        miss = h - s / n
    forced = new & (n == 0)
    dz = np.where(new, np.where(forced, 0.0, miss), h - f)
    return dz, new, forced | (np.abs(dz) > JUMP)


def _scatter(tilt: np.ndarray, rows: np.ndarray, cols: np.ndarray, dz: np.ndarray, radius: int, spacing: int,
             scale: float, hh: int, ww: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Add the moves into the tilt of the lattice windows within `radius` of them; (touched lattice ids in first
    touch order, and per (cell, window) pair its cell index and window id)."""
    cells, wins = [], []
    for q in range(rows.size):
        a = np.arange((max(rows[q] - radius, 0) + spacing - 1) // spacing, min(rows[q] + radius, hh - 1) // spacing + 1)
        b = np.arange((max(cols[q] - radius, 0) + spacing - 1) // spacing, min(cols[q] + radius, ww - 1) // spacing + 1)
        aa, bb = np.meshgrid(a, b, indexing="ij")
        wins.append((aa * tilt.shape[1] + bb).ravel())
        cells.append(np.full(aa.size, q))
    cells_a = np.concatenate(cells) if cells else np.empty(0, np.int64)
    wins_a = np.concatenate(wins) if wins else np.empty(0, np.int64)
    a, b = wins_a // tilt.shape[1], wins_a % tilt.shape[1]
    np.add.at(tilt[..., 0], (a, b), dz[cells_a] * (cols[cells_a] - b * spacing) * scale)
    np.add.at(tilt[..., 1], (a, b), dz[cells_a] * (rows[cells_a] - a * spacing) * scale)
    _, first = np.unique(wins_a, return_index=True)
    return wins_a[np.sort(first)], cells_a, wins_a


def _readers(lattice_ids: np.ndarray, width: int, spacing: int, offset: int, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) mask of the cells that read, as a candidate `offset` away or their own, the lattice windows given."""
    hh, ww = shape
    out = np.zeros(shape, bool)
    half = spacing // 2
    for lid in lattice_ids:
        a, b = divmod(int(lid), width)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r0, c0 = a * spacing - half - dr * offset, b * spacing - half - dc * offset
                out[max(r0, 0):min(r0 + spacing, hh), max(c0, 0):min(c0 + spacing, ww)] = True
    return out


def stale_cells(height: np.ndarray, fitted: np.ndarray, normal: np.ndarray, level: np.ndarray, tilt: np.ndarray,
                tilt_wide: np.ndarray, moved: np.ndarray, k: int, res: float, tau: float) -> np.ndarray:
    """refit_policy_kernels.stale_cells: the same arguments, the same writes into fitted and the lattices, the
    same cells."""
    hh, ww = height.shape
    moved = np.asarray(moved, np.int64)
    rows, cols = moved // ww, moved % ww
    near = _moves(height, fitted, normal, rows, cols, min(2, k), res)
    far = _moves(height, fitted, normal, rows, cols, k, res)
    use_far = near[1] & (near[2] & ~(np.abs(near[0]) > JUMP))  # no cell within 2 predicted it
    dz, new, forced = (np.where(use_far, f, n) for n, f in zip(near, far))
    fitted[rows, cols] = height[rows, cols]
    k2 = 2 * k
    s0, s1 = lattice_spacing(k)

    def full(radius: int) -> float:
        side = 2 * radius + 1
        return side * radius * (radius + 1) * side / 3.0

    known = np.isfinite(height)
    refit = np.zeros((hh, ww), bool)
    refit[rows[new], cols[new]] = True
    touched, cells, wins = _scatter(tilt, rows, cols, dz, k, s0, 1.0 / (full(k) * res), hh, ww)
    forced_w = np.isin(touched, wins[forced[cells]])
    t = tilt.reshape(-1, 2)[touched].T
    stale = forced_w | (np.abs(t[0]) > tau) | (np.abs(t[1]) > tau)
    tilt.reshape(-1, 2)[touched[stale]] = 0.0
    refit |= known & _readers(touched[stale], tilt.shape[1], s0, k, (hh, ww))
    touched, cells, wins = _scatter(tilt_wide, rows, cols, dz, k2, s1, 1.0 / (full(k2) * res), hh, ww)
    forced_w = np.isin(touched, wins[forced[cells]])
    flat = tilt_wide.reshape(-1, 3)
    blocks = ((rows[new] + s1 // 2) // s1) * tilt_wide.shape[1] + (cols[new] + s1 // 2) // s1
    np.add.at(flat[:, 2], blocks, 1.0)
    t = flat[touched].T
    stale = forced_w | (np.abs(t[0]) > tau) | (np.abs(t[1]) > tau)
    flat[touched[stale], :2] = 0.0
    refit |= known & (level != 0) & _readers(touched[stale], tilt_wide.shape[1], s1, k2, (hh, ww))
    full_blocks = np.unique(blocks[flat[blocks, 2] >= NEW_CELLS])
    flat[full_blocks, 2] = 0.0
    near = np.zeros((hh, ww), bool)
    for lid in full_blocks:
        a, b = divmod(int(lid), tilt_wide.shape[1])
        r0, c0 = a * s1 - s1 // 2 - 2 * k2, b * s1 - s1 // 2 - 2 * k2
        near[max(r0, 0):max(r0 + s1 + 4 * k2, 0), max(c0, 0):max(c0 + s1 + 4 * k2, 0)] = True
    refit |= known & ~np.isfinite(normal[..., 0]) & near
    return np.flatnonzero(refit.reshape(-1))
