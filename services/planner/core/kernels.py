"""Per-candidate arithmetic of the hot plugins, compiled (numba): one call per expansion instead of
dozens of small numpy calls. ``InformedHeuristic`` documents why its bound is admissible."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def _travel(px, py, gx, gy, tol, use_grid, dist, ox, oy, gres):
    d = max(math.hypot(px - gx, py - gy) - tol, 0.0)
    if use_grid:
        h, w = dist.shape
        c = min(max(int(math.floor((px - ox) / gres)), 0), w - 1)
        r = min(max(int(math.floor((py - oy) / gres)), 0), h - 1)
        d = max(d, dist[r, c])
    return d


@njit(cache=True)
def _table_steps(rx, ry, ryaw, layer, flat, n, half, res, bins, tol_xy, tol_yaw, reach, turn, edge, back):
    dist = math.hypot(rx, ry)
    dyaw = _wrap(ryaw)
    floor = math.ceil(max(max(dist - tol_xy, 0.0) / reach, (abs(dyaw) - tol_yaw - math.pi / bins) / turn) - 1e-9)
    i = int(np.rint(rx / res)) + half
    j = int(np.rint(ry / res)) + half
    kf = dyaw * bins / TWO_PI
    k = int(np.rint(kf)) % bins
    if i < 0 or i >= n or j < 0 or j >= n or abs(kf - np.rint(kf)) >= 1e-3:
        return floor
    val = float(flat[((layer * n + i) * n + j) * bins + k])
    leave = math.ceil(max(edge - dist, 0.0) / reach - 1e-9) + back
    return max(min(val, max(leave, floor)), floor)


@njit(cache=True)
def _lattice_steps(px, py, pyaw, same, gx, gy, gyaw, mirror, flat, lt):
    """A lattice table's steps (``StepTable.lattice_steps``), 0 where it says nothing. lt: (use, n, half, res,
    bins, tol_xy, tol_yaw, reach, turn, edge, back, q, offset of its counts in ``flat``)."""
    if lt[0] == 0.0:
        return 0.0
    n, half, res, bins = int(lt[1]), int(lt[2]), lt[3], int(lt[4])
    b = TWO_PI / bins
    dyaw = _wrap(pyaw - gyaw)
    floor = math.ceil(max(max(math.hypot(px - gx, py - gy) - lt[5], 0.0) / lt[7],
                          (abs(dyaw) - lt[6] - b / 2) / lt[8]) - 1e-9)
    fi, fj, kf = px / res, py / res, pyaw / b
    ci, cj, ck = np.rint(fi), np.rint(fj), np.rint(kf)
    if abs(fi - ci) > 1e-6 or abs(fj - cj) > 1e-6 or abs(kf - ck) > 1e-3:
        return 0.0
    di = int(ci) - int(np.rint(gx / res))
    dj = int(cj) - int(np.rint(gy / res))
    k = int(ck)
    if mirror:
        dj, k = -dj, -k
    q = int(lt[11])
    for _ in range(q):
        di, dj = dj, -di
    k = (k - q * (bins // 4)) % bins
    i, j = di + half, dj + half
    if i < 0 or i >= n or j < 0 or j >= n:
        return 0.0
    layer = 0 if same else 1
    val = float(flat[int(lt[12]) + ((layer * n + i) * n + j) * bins + k])
    leave = math.ceil(max(lt[9] - math.hypot(di, dj) * res, 0.0) / lt[7] - 1e-9) + lt[10]
    return max(min(val, max(leave, floor)), floor)


@njit(cache=True)
def _frame(goal, target, tab):
    """(yaw, cos, sin) of the goal foot's yaw bin: the frame ``_lookup`` looks the coarse table up in."""
    b = TWO_PI / tab[3]
    gyaw = np.rint(goal[target, 2] / b) * b
    return gyaw, math.cos(gyaw), math.sin(gyaw)


@njit(cache=True)
def _lookup(px, py, pyaw, leg, target, goal, flat, tab, frame):
    """Table steps until a foot of ``target`` stands on its goal foot, from a foot of ``leg`` just placed: the
    coarse table (in the frame of the goal foot's yaw bin, ``_frame``) and the target's lattice table
    (``tab[10 + 13 * target:]``, its counts after the coarse ones in ``flat``), the larger."""
    gyaw, c, s = frame
    dx, dy = px - goal[target, 0], py - goal[target, 1]
    rx, ry, ryaw = c * dx + s * dy, -s * dx + c * dy, pyaw - gyaw
    if target == 1:
        ry, ryaw = -ry, -ryaw
    v = _table_steps(rx, ry, ryaw, 0 if target == leg else 1, flat, int(tab[0]), int(tab[1]), tab[2],
                     int(tab[3]), tab[4], tab[5], tab[6], tab[7], tab[8], tab[9])
    lv = _lattice_steps(px, py, pyaw, target == leg, goal[target, 0], goal[target, 1], gyaw, target == 1, flat,
                        tab[10 + 13 * target:23 + 13 * target])
    return max(v, lv)


@njit(cache=True)
def admissible(x, y, yaw, leg, sx, sy, syaw, has_stance, goal, tol_xy, tol_yaw, cost, reach, table, flat, tab,
               use_grid, dist0, dist1, grid, unreachable):
    """h per candidate foot (x, y, yaw) of ``leg`` with the other foot at (sx, sy, syaw).

    goal: (2, 3) goal feet x, y, yaw; cost: (per_step, per_metre, per_radian, scale); reach: (two-step reach,
    two-step turn, two-step turn on the lattice); tab: (n, half, res, bins, tol_xy, tol_yaw, reach, turn, edge,
    back, then per goal foot 13 of its lattice table: ``_lattice_steps``); flat: the coarse table's counts, then
    the lattice tables'; grid: (ox, oy, res)."""
    m = len(x)
    out = np.empty(m)
    o = 1 - leg
    gd = dist0 if leg == 0 else dist1
    od = dist1 if leg == 0 else dist0
    swing_reach, swing_turn, own_turn = reach[0], reach[1], reach[2]
    d_st, t_st, other_own, e_st, u_st = 0.0, 0.0, 0.0, 0.0, 0.0
    if has_stance:
        d_st = _travel(sx, sy, goal[o, 0], goal[o, 1], tol_xy, use_grid, od, grid[0], grid[1], grid[2])
        u_st = abs(_wrap(goal[o, 2] - syaw))
        t_st = max(u_st - tol_yaw, 0.0)
        e_st = max(math.hypot(sx - goal[o, 0], sy - goal[o, 1]), d_st)
        other_own = max(math.ceil(min(d_st, 1e6) / swing_reach - 1e-9), math.ceil(t_st / swing_turn - 1e-9))
    s_own, s_other = 0.0, 0.0
    f_leg = f_o = (0.0, 1.0, 0.0)
    if table:
        f_leg, f_o = _frame(goal, leg, tab), _frame(goal, o, tab)
    if table and has_stance:
        # the stance was placed one step before: what it still needs, less that step
        s_own = _lookup(sx, sy, syaw, o, o, goal, flat, tab, f_o) - 1.0
        s_other = _lookup(sx, sy, syaw, o, leg, goal, flat, tab, f_leg) - 1.0
    for q in range(m):
        d_f = _travel(x[q], y[q], goal[leg, 0], goal[leg, 1], tol_xy, use_grid, gd, grid[0], grid[1], grid[2])
        u_f = abs(_wrap(goal[leg, 2] - yaw[q]))
        t_f = max(u_f - tol_yaw, 0.0)
        own = max(math.ceil(min(d_f, 1e6) / swing_reach - 1e-9), math.ceil(t_f / own_turn - 1e-9))
        steps = max(max(2.0 * own, 2.0 * other_own - 1.0), 1.0)
        if table:
            v_own = max(_lookup(x[q], y[q], yaw[q], leg, leg, goal, flat, tab, f_leg), s_other)
            v_other = max(_lookup(x[q], y[q], yaw[q], leg, o, goal, flat, tab, f_o), s_own)
            steps = max(steps, max(max(v_own, v_other), min(v_own, v_other) + 1.0))
        if has_stance:
            # the closing step puts one foot exactly on its goal foot: that foot's tolerance is not free
            e_f = max(math.hypot(x[q] - goal[leg, 0], y[q] - goal[leg, 1]), d_f)
            motion = min(cost[1] * (e_f + d_st) + cost[2] * (u_f + t_st), cost[1] * (d_f + e_st) + cost[2] * (t_f + u_st))
        else:
            motion = cost[1] * d_f + cost[2] * t_f
        val = cost[3] * (cost[0] * steps + motion)
        if use_grid and not (math.isfinite(d_f) and math.isfinite(d_st)):
            val = unreachable
        out[q] = val
    return out


@njit(cache=True)
def guide(x, y, yaw, gx, gy, gyaw, dist, heading, use_heading, ox, oy, res, d_other, t_other, has_stance, k):
    """The guide's estimate per candidate (``TerrainGuide.estimate``). k: (scale, dist_w, step_cost, max_step,
    max_turn, angle_cost, tol_xy, heading_cost, heading_near, unreachable)."""
    m = len(x)
    out = np.empty(m)
    h, w = dist.shape
    for q in range(m):
        c = min(max(int((x[q] - ox) / res), 0), w - 1)
        r = min(max(int((y[q] - oy) / res), 0), h - 1)
        e = math.hypot(x[q] - gx, y[q] - gy)
        d = max(dist[r, c], e)
        turn = abs(_wrap(gyaw - yaw[q]))
        pull = 0.0
        if use_heading:
            far = min(max(e / k[8] - 0.5, 0.0), 1.0)
            bearing = heading[r, c]
            if not math.isfinite(bearing):
                bearing = math.atan2(gy - y[q], gx - x[q])
            off = abs(_wrap(bearing - yaw[q]))
            turn += far * (off + abs(_wrap(gyaw - bearing)) - turn)
            pull = k[7] * far * off
        if has_stance:
            d += d_other
            turn += t_other
        else:
            d, turn = 2.0 * d, 2.0 * turn
        steps = max(d / (2.0 * k[3]), turn / k[4]) + (2.0 if e > k[6] else 1.0)
        val = k[0] * (k[1] * d + k[2] * steps) + k[5] * turn + pull
        out[q] = val if math.isfinite(d) else k[9]
    return out


@njit(cache=True)
def band_max(grid, ox, oy, res, step, x0, y0, x1, y1):
    """Highest value of ``grid`` sampled along each segment (x0, y0) -> (x1[i], y1[i]), at most ``step`` apart
    (the swing clearance of ``StepDynamicsPostProcess``; each segment sampled on its own, so a candidate's
    answer does not depend on the others in its batch)."""
    m = len(x1)
    out = np.empty(m)
    hh, ww = grid.shape
    inv = 1.0 / res
    for i in range(m):
        n = int(math.ceil(math.hypot(x1[i] - x0, y1[i] - y0) / step)) + 2
        best = -np.inf
        for k in range(n):
            t = k / (n - 1)
            px = x0 + (x1[i] - x0) * t
            py = y0 + (y1[i] - y0) * t
            c = min(max(int((px - ox) * inv), 0), ww - 1)
            r = min(max(int((py - oy) * inv), 0), hh - 1)
            v = grid[r, c]
            if v > best:
                best = v
        out[i] = best
    return out


@njit(cache=True)
def _height(hpad, inv, ox, oy, px, py):
    """``ElevationMap.heights_at`` of one point: bilinear where the four cells are known, else the cell, else NaN."""
    h, w = hpad.shape[0] - 2, hpad.shape[1] - 2
    gx, gy = (px - ox) * inv, (py - oy) * inv
    cx, cy = int(math.floor(gx)), int(math.floor(gy))
    cx = w if cx < 0 or cx > w else cx
    cy = h if cy < 0 or cy > h else cy
    fx, fy = math.floor(gx + 0.5), math.floor(gy + 0.5)
    tx, ty = gx + 0.5 - fx, gy + 0.5 - fy
    bx, by = int(fx), int(fy)
    bx = w if bx < 0 or bx > w else bx
    by = h if by < 0 or by > h else by
    v = ((1 - tx) * (1 - ty) * hpad[by, bx] + tx * (1 - ty) * hpad[by, bx + 1]
         + (1 - tx) * ty * hpad[by + 1, bx] + tx * ty * hpad[by + 1, bx + 1])
    if math.isfinite(v):
        return v
    return hpad[cy + 1, cx + 1]


def cell_block_max(hpad: np.ndarray) -> np.ndarray:
    """(H + 1, W + 1) highest known height of each 2 x 2 block of ``hpad`` (-inf where none is known): a
    bound on ``_height`` at any point whose bilinear cells are that block (its fallback cell is one of them)."""
    with np.errstate(invalid="ignore"):
        q = np.stack([hpad[:-1, :-1], hpad[1:, :-1], hpad[:-1, 1:], hpad[1:, 1:]])
        return np.where(np.isnan(q), -np.inf, q).max(axis=0)


def box_window_max(bmax: np.ndarray, u: np.ndarray, v: np.ndarray, inv: float) -> tuple[np.ndarray, int]:
    """(``bmax`` maximum-filtered over a square of half-width r, r): r block cells reach every sample of a box
    (offsets u, v round its centre, 1 / resolution ``inv``), so one read at the centre bounds the whole box."""
    from scipy import ndimage
    r = int(math.ceil(float(np.hypot(u, v).max(initial=0.0)) * inv)) + 1
    return ndimage.maximum_filter(bmax, size=2 * r + 1, mode="nearest"), r


@njit(cache=True)
def box_clear(hpad, bmax, wmax, r, inv, ox, oy, cx, cy, yaw, u, v, limit):
    """Per box (centre cx, cy, heading yaw, sample offsets u, v in its frame): no sampled terrain above
    ``limit`` (the upper-body check against the terrain). ``wmax`` (``box_window_max``) bounds a whole box
    away from the map's edges with one read, ``bmax`` (``cell_block_max``) each sample; only samples whose
    bound exceeds the limit are interpolated, so the answer is the same."""
    m = len(cx)
    out = np.ones(m, np.bool_)
    h, w = hpad.shape[0] - 2, hpad.shape[1] - 2
    for i in range(m):
        lim = limit[i]
        gx = int(math.floor((cx[i] - ox) * inv + 0.5))
        gy = int(math.floor((cy[i] - oy) * inv + 0.5))
        if gx - r >= 0 and gx + r <= w and gy - r >= 0 and gy + r <= h and wmax[gy, gx] <= lim:
            continue
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        for k in range(len(u)):
            px, py = cx[i] + c * u[k] - s * v[k], cy[i] + s * u[k] + c * v[k]
            bx = int(math.floor((px - ox) * inv + 0.5))
            by = int(math.floor((py - oy) * inv + 0.5))
            bx = w if bx < 0 or bx > w else bx
            by = h if by < 0 or by > h else by
            if bmax[by, bx] <= lim:
                continue
            if _height(hpad, inv, ox, oy, px, py) > lim:
                out[i] = False
                break
    return out


_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel once, so no plan pays for it."""
    global _WARM
    if _WARM:
        return
    one, z2 = np.zeros(1), np.zeros((1, 1))
    admissible(one, one, one, 0, 0.0, 0.0, 0.0, True, np.zeros((2, 3)), 0.05, 0.1, np.ones(4), np.full(3, 0.8), True,
               np.zeros(8, np.uint8), np.concatenate([[2.0, 0.0, 0.04, 1.0, 0.05, 0.1, 0.4, 0.4, 1.0, 1.0],
                                                      np.zeros(26)]), True, z2, z2, np.array([0.0, 0.0, 0.1]), 1000.0)
    guide(one, one, one, 0.0, 0.0, 0.0, z2, z2, True, 0.0, 0.0, 0.1, 0.0, 0.0, True, np.ones(10))
    band_max(np.zeros((1, 1), np.float32), 0.0, 0.0, 0.02, 0.1, 0.0, 0.0, one, one)
    box_clear(np.zeros((3, 3)), np.zeros((2, 2)), np.zeros((2, 2)), 1, 50.0, 0.0, 0.0, one, one, one, one, one, one)
    from common.terrain.terrain_map import ElevationMap
    ElevationMap.empty(0.02, (0.0, 0.2), (0.0, 0.2)).align_feet([0.1], [0.1], [0.0])  # the sole placement kernel
    from services.planner.core.state import Lattice
    Lattice.covering(0.02, 32, (0.0, 0.2), (0.0, 0.2)).snap_unique(one, one, one)
    from services.planner.placement import store_kernels as pk
    keys, values, placed = np.zeros(1, np.int64), np.zeros((1, 6), np.float32), np.zeros(1, np.int32)
    pk.lookup(keys, 1, 1, 0, 0, 1, placed, np.ones(1, np.int32))
    pk.put(values, placed, keys, np.int32(1), one, np.ones(1, np.bool_), one, one, one, one, one)
    pk.gather(values, keys)
    _WARM = True
