"""``InformedHeuristic.estimate`` compiled (numba): the admissible cost-to-go per candidate, one call per
expansion. Shared by the Python search (through the plugin) and the compiled search (``fused_expand.expand``);
``InformedHeuristic`` documents why the bound is admissible."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.numba_math import TWO_PI, wrap_angle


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
    dyaw = wrap_angle(ryaw)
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
    """A lattice table's steps, 0 where it says nothing. lt: (use, n, half, res, bins, tol_xy, tol_yaw, reach,
    turn, edge, back, q, offset of its counts in ``flat``).

    Reference: services.planner.heuristic.step_table:StepTable.lattice_steps"""
    if lt[0] == 0.0:
        return 0.0
    n, half, res, bins = int(lt[1]), int(lt[2]), lt[3], int(lt[4])
    b = TWO_PI / bins
    dyaw = wrap_angle(pyaw - gyaw)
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
    the lattice tables'; grid: (ox, oy, res).

    Reference: services.planner.plugins.informed_heuristic:InformedHeuristic.estimate_reference"""
    m = len(x)
    out = np.empty(m)
    o = 1 - leg
    gd = dist0 if leg == 0 else dist1
    od = dist1 if leg == 0 else dist0
    swing_reach, swing_turn, own_turn = reach[0], reach[1], reach[2]
    d_st, t_st, other_own, e_st, u_st = 0.0, 0.0, 0.0, 0.0, 0.0
    if has_stance:
        d_st = _travel(sx, sy, goal[o, 0], goal[o, 1], tol_xy, use_grid, od, grid[0], grid[1], grid[2])
        u_st = abs(wrap_angle(goal[o, 2] - syaw))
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
        u_f = abs(wrap_angle(goal[leg, 2] - yaw[q]))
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
