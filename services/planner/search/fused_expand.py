"""One expansion of the compiled search: the stock plugins' per-candidate rules in numba.

Each function restates a Python rule of the stock plugins, which stays the reference (tests/planner/test_fused.py
checks that both searches expand the same states and return the same plan):
- ``candidate_cells``: ``ReachabilityStateGenerator.generate`` and ``FootstepEnvironment.candidates``;
- ``_reach_and_cost``: ``ReachabilityPolygon.reachable`` / ``RotateTranslateRotate.reachable``,
  ``ElevationTerrainModel`` validity, ``StepBoundaryCost``, and the constant, euclidean and ground-contact costs;
- ``_grids_clear``: ``FootCollisionCheck`` and ``OccupancyGridCollisionCheck``;
- ``_clear``: ``UpperBodyCollisionCheck`` (``collision_kernel.box_clear``, shared) and
  ``StepDynamicsPostProcess``'s swing limit (``swing_kernel.swept_within``, shared);
- ``expand``: ``FootstepEnvironment.expand``, with ``InformedHeuristic`` (``informed_heuristic_kernel.admissible``,
  shared) and ``TerrainGuide`` (``guide_kernel.guide``, shared).
A change to one of those plugins' rules belongs here too.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.core.lattice_kernels import snap_unique
from services.planner.core.numba_math import wrap_angle
from services.planner.heuristic import guide_kernel
from services.planner.placement import store_kernels as placement_kernels
from services.planner.plugins import collision_kernel, informed_heuristic_kernel, swing_kernel
from services.planner.search.fused_layout import (
    DX,
    DY,
    DYAW,
    DZ,
    I_BINS,
    I_BODY,
    I_BODY_GRID,
    I_BODY_REACH,
    I_CENTRE_GRID,
    I_DYN_GRID,
    I_FOOT_GRID,
    I_FOOT_OUTSIDE,
    I_H,
    I_HAS_DYN,
    I_HAS_POLY,
    I_HAS_RTR,
    I_IX0,
    I_IY0,
    I_MAX_STEPS,
    I_STORE_DX,
    I_STORE_DY,
    I_STORE_W,
    I_USE_GUIDE,
    I_USE_HEADING,
    I_W,
    INTR,
    K_CONST,
    K_CONTACT,
    K_EUCLID,
    KEY,
    P_B_DZ,
    P_B_HEIGHT,
    P_B_LONG,
    P_B_MIN_SEP,
    P_B_PITCH,
    P_B_ROLL,
    P_B_YAW_REL,
    P_B_YAW_SEP,
    P_BIN,
    P_BODY_INV,
    P_BODY_MIN,
    P_BODY_OX,
    P_BODY_OY,
    P_BODY_X,
    P_BODY_Y,
    P_BODYG_OX,
    P_BODYG_OY,
    P_BODYG_RES,
    P_CELL,
    P_CONTACT_MIN,
    P_DYN_HALF,
    P_DYN_LEN,
    P_DYN_OX,
    P_DYN_OY,
    P_DYN_RES,
    P_DYN_STEP,
    P_DYN_WID,
    P_EUC_ROT,
    P_EUC_W,
    P_FOOT_OX,
    P_FOOT_OY,
    P_FOOT_RES,
    P_GUIDE_OX,
    P_GUIDE_OY,
    P_GUIDE_RES,
    P_MARGIN,
    P_MAX_DZ,
    P_MAX_INTR,
    P_MAX_PITCH,
    P_MAX_RISK,
    P_MAX_ROLL,
    P_MAX_SWING,
    P_MAX_UNK,
    P_MIN_SUP,
    P_RAST_RES,
    P_RAST_X,
    P_RAST_Y,
    P_REACH,
    P_RTR_EPS,
    P_RTR_SEP,
    P_RTR_SHIFT,
    P_RTR_TOL,
    P_STEP_COST,
    P_SWING,
    P_TOL_XY,
    P_UNKNOWN_RISK,
    P_YAW_HI,
    P_YAW_LO,
    P_YAW_TOL,
    PITCH,
    ROLL,
    ROWS,
    SUP,
    UNK,
    YAW,
    X,
    Y,
    Z,
)
from services.planner.search.fused_state import at_goal


@njit(cache=True, nogil=True)
def _relative(b, sx, sy, syaw, sz, sign):
    """dx, dy, dyaw, dz of the batch's columns relative to the stance foot (``StepBatch.build``)."""
    c, s = math.cos(syaw), math.sin(syaw)
    for i in range(b.shape[1]):
        ox, oy = b[X, i] - sx, b[Y, i] - sy
        b[DX, i] = c * ox + s * oy
        b[DY, i] = sign * (-s * ox + c * oy)
        b[DYAW, i] = sign * wrap_angle(b[YAW, i] - syaw)
        b[DZ, i] = b[Z, i] - sz


@njit(cache=True, nogil=True)
def _rtr(b, i, fp):
    """Whether one column's step rotates or translates, not both.

    Reference: services.planner.plugins.reachability:RotateTranslateRotate.reachable"""
    lateral = abs(b[DY, i] - fp[P_RTR_SEP])
    forward = abs(b[DX, i])
    if abs(b[DYAW, i]) > fp[P_RTR_EPS]:
        return forward <= fp[P_RTR_SHIFT] and lateral <= fp[P_RTR_TOL]
    return forward <= fp[P_RTR_TOL] or lateral <= fp[P_RTR_TOL]


@njit(cache=True, nogil=True)
def candidate_cells(st, leg, fp, ip, prims, placed, dirty):
    """Generated, snapped, terrain-free-filtered candidates of a stance: (cell keys, x, y, yaw, store keys, needs
    placing), what the reference computes up to the placement look-up.

    Reference: services.planner.search.environment:FootstepEnvironment.candidates"""
    sign = 1.0 if leg == 0 else -1.0
    sx, sy, syaw = st[1], st[2], st[6]
    c, s = math.cos(syaw), math.sin(syaw)
    n = prims.shape[0]
    gx, gy, gyaw = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        dx, dy, dyaw = prims[i, 0], sign * prims[i, 1], sign * prims[i, 2]
        gx[i] = sx + c * dx - s * dy
        gy[i] = sy + s * dx + c * dy
        gyaw[i] = syaw + dyaw
    ck, x, y, yaw = snap_unique(gx, gy, gyaw, fp[P_CELL], fp[P_BIN], ip[I_BINS], ip[I_IX0], ip[I_IY0], ip[I_W],
                                ip[I_H])
    m = ck.size
    if ip[I_HAS_RTR]:
        keep = np.ones(m, np.bool_)
        flat = np.empty((ROWS, m))
        flat[X], flat[Y], flat[YAW] = x, y, yaw
        flat[Z] = st[3]
        _relative(flat, sx, sy, syaw, st[3], sign)
        for i in range(m):
            keep[i] = _rtr(flat, i, fp)
        idx = np.flatnonzero(keep)
        ck, x, y, yaw = ck[idx], x[idx], y[idx], yaw[idx]
    wk, todo = placement_kernels.lookup(ck, ip[I_BINS], ip[I_W], ip[I_STORE_DX], ip[I_STORE_DY], ip[I_STORE_W],
                                        placed, dirty)
    return m, ck, x, y, yaw, wk, todo


@njit(cache=True, nogil=True)
def _reach_and_cost(b, prefiltered, st, bf, leg, fp, ip, costs, raster):
    """(surviving columns, cost) after the reachability rules and the step costs of
    ``FootstepEnvironment.evaluate`` (its collision and swing checks are ``_clear``: every rule is decided per
    column, so the order they run in changes nothing)."""
    n = b.shape[1]
    keep = np.ones(n, np.bool_)
    rx, ry, rres = fp[P_RAST_X], fp[P_RAST_Y], fp[P_RAST_RES]
    nx, ny = raster.shape
    for i in range(n):
        ok = True
        if ip[I_HAS_RTR] and not prefiltered:
            ok = _rtr(b, i, fp)
        if ok and ip[I_HAS_POLY]:
            ok = (b[DYAW, i] >= fp[P_YAW_LO] - fp[P_YAW_TOL] and b[DYAW, i] <= fp[P_YAW_HI] + fp[P_YAW_TOL]
                  and abs(b[DZ, i]) <= fp[P_MAX_DZ] and abs(b[ROLL, i]) <= fp[P_MAX_ROLL]
                  and abs(b[PITCH, i]) <= fp[P_MAX_PITCH])
            if ok:
                ci = np.int64(math.floor((b[DX, i] - rx) / rres))
                cj = np.int64(math.floor((b[DY, i] - ry) / rres))
                ok = ci >= 0 and ci < nx and cj >= 0 and cj < ny and raster[min(max(ci, 0), nx - 1),
                                                                            min(max(cj, 0), ny - 1)]
        keep[i] = ok
    b = b[:, np.flatnonzero(keep)]
    n = b.shape[1]
    syaw = st[6]
    bx, by, bz, byaw = bf[1], bf[2], bf[3], bf[6]
    cost = np.empty(n)
    keep = np.ones(n, np.bool_)
    sign = 1.0 if leg == 0 else -1.0
    prev = -sign * wrap_angle(syaw - byaw)
    for i in range(n):
        c, cm, r, rm, ok = 0.0, 1.0, 0.0, 1.0, True
        for kind in costs:
            if kind == K_CONST:
                c = c + fp[P_STEP_COST]
            elif kind == K_EUCLID:
                d = math.sqrt((b[X, i] - bx) ** 2 + (b[Y, i] - by) ** 2 + (b[Z, i] - bz) ** 2)
                e = fp[P_EUC_W] * d
                if fp[P_EUC_ROT] != 0.0:
                    e = e + fp[P_EUC_ROT] * abs(wrap_angle(b[YAW, i] - byaw))
                c = c + e
            elif kind == K_CONTACT:
                s = min(max(b[SUP, i], 1e-6), 1.0)
                mult = 1.0 / s if s < 1.0 else 1.0
                cm = cm * mult
                rm = rm * mult
                r = r + fp[P_UNKNOWN_RISK] * b[UNK, i]
                ok = ok and b[SUP, i] >= fp[P_CONTACT_MIN]
            else:
                ok = ok and abs(b[DZ, i]) < fp[P_B_DZ] and not (abs(b[DYAW, i]) >= fp[P_B_YAW_SEP]
                                                                and abs(b[DY, i]) <= fp[P_B_MIN_SEP])
                cur = b[DYAW, i]
                grow = 0.0
                if np.sign(cur) == np.sign(prev) or prev == 0.0:
                    grow = max(abs(cur) - abs(prev), 0.0)
                risk = (max(0.0, b[DX, i] - fp[P_B_LONG]) + fp[P_B_ROLL] * abs(b[ROLL, i])
                        + fp[P_B_PITCH] * abs(b[PITCH, i]) + fp[P_B_YAW_REL] * grow + fp[P_B_HEIGHT] * abs(b[DZ, i]))
                c = c + risk * risk
                r = r + risk
        cost[i] = c * cm
        keep[i] = ok and r * rm < fp[P_MAX_RISK] and math.isfinite(cost[i])
    idx = np.flatnonzero(keep)
    return b[:, idx], cost[idx]


@njit(cache=True, nogil=True)
def _occupied(grid, ox, oy, res, x, y, outside):
    """Occupancy of the grid cell containing one point; ``outside`` off the grid.

    Reference: services.planner.core.plugin_types:OccupancyGrid.occupied_at"""
    c = np.int64(math.floor((x - ox) / res))
    r = np.int64(math.floor((y - oy) / res))
    h, w = grid.shape
    if c < 0 or c >= w or r < 0 or r >= h:
        return outside
    return grid[r, c]


@njit(cache=True, nogil=True)
def _rect_hits(grid, ox, oy, res, cx, cy, yaw, u, v, outside):
    """Whether any sample (offsets u, v) of a yawed rectangle lies on an occupied cell (``rectangle_samples``)."""
    c, s = math.cos(yaw), math.sin(yaw)
    for k in range(u.size):
        if _occupied(grid, ox, oy, res, cx + c * u[k] - s * v[k], cy + s * u[k] + c * v[k], outside):
            return True
    return False


@njit(cache=True, nogil=True)
def _grids_clear(b, st, fp, ip, grids, ok):
    """The occupancy-grid collision checks: the sole (``FootCollisionCheck``), the sole's centre
    (``OccupancyGridCollisionCheck``) and the upper body on the body-level grid (``UpperBodyCollisionCheck``)."""
    foot, body, fu, fv, gu, gv = grids
    sx, sy, syaw = st[1], st[2], st[6]
    for i in range(b.shape[1]):
        if not ok[i]:
            continue
        if ip[I_FOOT_GRID] and _rect_hits(foot, fp[P_FOOT_OX], fp[P_FOOT_OY], fp[P_FOOT_RES], b[X, i], b[Y, i],
                                          b[YAW, i], fu, fv, ip[I_FOOT_OUTSIDE] != 0):
            ok[i] = False
            continue
        if ip[I_CENTRE_GRID] and _occupied(foot, fp[P_FOOT_OX], fp[P_FOOT_OY], fp[P_FOOT_RES], b[X, i], b[Y, i],
                                           True):
            ok[i] = False
            continue
        if ip[I_BODY_GRID]:
            yaw = syaw + 0.5 * wrap_angle(b[YAW, i] - syaw)
            c, s = math.cos(yaw), math.sin(yaw)
            cx = 0.5 * (b[X, i] + sx) + c * fp[P_BODY_X] - s * fp[P_BODY_Y]
            cy = 0.5 * (b[Y, i] + sy) + s * fp[P_BODY_X] + c * fp[P_BODY_Y]
            if _rect_hits(body, fp[P_BODYG_OX], fp[P_BODYG_OY], fp[P_BODYG_RES], cx, cy, yaw, gu, gv, False):
                ok[i] = False


@njit(cache=True, nogil=True)
def _clear(b, st, bf, fp, ip, hpad, bmax, wmax, bu, bv, ex, dyn, grids):
    """Which columns pass the collision checks and the swing clearance (``evaluate``'s collision and
    post-processing plugins); ``bu``, ``bv``: the upper-body box's samples and ``ex`` the box its check leaves out
    (for a step from the start: the bare box, and the body's box there)."""
    n = b.shape[1]
    ok = np.ones(n, np.bool_)
    if n and (ip[I_FOOT_GRID] or ip[I_CENTRE_GRID] or ip[I_BODY_GRID]):
        _grids_clear(b, st, fp, ip, grids, ok)
    if n and ip[I_BODY]:
        sx, sy, sz, syaw = st[1], st[2], st[3], st[6]
        cx, cy, cyaw, lim = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        for i in range(n):
            yaw = syaw + 0.5 * wrap_angle(b[YAW, i] - syaw)
            c, s = math.cos(yaw), math.sin(yaw)
            cx[i] = 0.5 * (b[X, i] + sx) + c * fp[P_BODY_X] - s * fp[P_BODY_Y]
            cy[i] = 0.5 * (b[Y, i] + sy) + s * fp[P_BODY_X] + c * fp[P_BODY_Y]
            cyaw[i] = yaw
            lim[i] = 0.5 * (b[Z, i] + sz) + fp[P_BODY_MIN]
        free = collision_kernel.box_clear(hpad, bmax, wmax, ip[I_BODY_REACH], fp[P_BODY_INV], fp[P_BODY_OX], fp[P_BODY_OY],
                                 cx, cy, cyaw, bu, bv, lim, ex)
        for i in range(n):
            ok[i] = ok[i] and free[i]
    if n and ip[I_HAS_DYN] and ip[I_DYN_GRID]:
        lim = np.maximum(b[Z], bf[3]) + (fp[P_MAX_SWING] - fp[P_MARGIN])
        clear = swing_kernel.swept_within(dyn[1], dyn[0], fp[P_DYN_OX], fp[P_DYN_OY], fp[P_DYN_RES], fp[P_DYN_STEP],
                                          fp[P_DYN_HALF], fp[P_DYN_LEN], fp[P_DYN_WID], bf[1], bf[2], bf[6],
                                          np.ascontiguousarray(b[X]), np.ascontiguousarray(b[Y]),
                                          np.ascontiguousarray(b[YAW]), lim)
        for i in range(n):
            ok[i] = ok[i] and clear[i] and fp[P_SWING] <= fp[P_MAX_SWING]
    return ok


@njit(cache=True, nogil=True)
def _guide_other(leg, x, y, yaw, goal, gdist, ghead, fp, ip, gk):
    """``TerrainGuide._distance`` and ``_stance_turn`` of the foot of ``leg`` at (x, y, yaw)."""
    h, w = gdist.shape[1], gdist.shape[2]
    c = min(max(int((x - fp[P_GUIDE_OX]) / fp[P_GUIDE_RES]), 0), w - 1)
    r = min(max(int((y - fp[P_GUIDE_OY]) / fp[P_GUIDE_RES]), 0), h - 1)
    gx, gy, gyaw = goal[leg, 1], goal[leg, 2], goal[leg, 6]
    d = max(float(gdist[leg, r, c]), math.hypot(x - gx, y - gy))
    turn = abs(wrap_angle(gyaw - yaw))
    if not ip[I_USE_HEADING]:
        return d, turn
    far = min(max(math.hypot(x - gx, y - gy) / gk[8] - 0.5, 0.0), 1.0)
    bearing = float(ghead[leg, r, c])
    if not math.isfinite(bearing):
        bearing = math.atan2(gy - y, gx - x)
    return d, turn + far * (abs(wrap_angle(bearing - yaw)) + abs(wrap_angle(gyaw - bearing)) - turn)


@njit(cache=True, nogil=True)
def expand(st, bf, depth, gs, g1, ck, x, y, yaw, wk, fp, ip, goal, values, costs, raster, hpad, bmax, wmax, bu, bv,
            ex, dyn, grids, adm, gdist, ghead, gk):
    """(successor keys, costs, heuristics, shaping) of stance ``st`` (placed after ``bf``, reached at cost ``gs``)
    from its candidates (``candidate_cells``, every cell placed), less the successors whose g it would not lower
    (the search skips those: they need no heuristic). ``bu``, ``bv``, ``ex``: the upper-body box's samples, grown
    by the planning margin, and nothing left out, or for the start stance's steps the bare box's and the body's
    box there (``UpperBodyCollisionCheck._clear``).

    Reference: services.planner.search.environment:FootstepEnvironment.expand"""
    leg = 1 - int(st[0])
    sign = 1.0 if leg == 0 else -1.0
    k = ck.size
    b = np.empty((ROWS, k))
    cpl = ip[I_BINS] * ip[I_W] * ip[I_H]
    ok = np.empty(k, np.bool_)
    for i in range(k):
        v = values[wk[i]]
        z = float(v[0])
        b[X, i], b[Y, i], b[YAW, i], b[Z, i] = x[i], y[i], yaw[i], z
        b[ROLL, i], b[PITCH, i], b[SUP, i], b[UNK, i], b[INTR, i] = v[1], v[2], v[3], v[4], v[5]
        b[KEY, i] = ck[i] + leg * cpl
        ok[i] = (math.isfinite(z) and b[SUP, i] >= fp[P_MIN_SUP] and b[INTR, i] <= fp[P_MAX_INTR]
                 and b[UNK, i] <= fp[P_MAX_UNK])
    b = b[:, np.flatnonzero(ok)]
    _relative(b, st[1], st[2], st[6], st[3], sign)
    b, cost = _reach_and_cost(b, True, st, bf, leg, fp, ip, costs, raster)
    n = b.shape[1]
    if ip[I_MAX_STEPS] and n:
        g, gs = leg, int(st[0])
        es = max(math.hypot(st[1] - goal[gs, 1], st[2] - goal[gs, 2]), 0.0)
        other_foot = max(2 * math.ceil(es / fp[P_REACH]) - 1, 1)
        keep = np.empty(n, np.bool_)
        for i in range(n):
            e = max(math.hypot(b[X, i] - goal[g, 1], b[Y, i] - goal[g, 2]) - fp[P_TOL_XY], 0.0)
            keep[i] = depth + 1 + max(2 * math.ceil(e / fp[P_REACH]), other_foot) <= ip[I_MAX_STEPS]
        idx = np.flatnonzero(keep)
        b, cost = b[:, idx], cost[idx]
        n = b.shape[1]
    better = np.empty(n, np.bool_)
    for i in range(n):
        cur = g1[np.int64(b[KEY, i])]
        better[i] = cur == 0.0 or gs + cost[i] + 1.0 < cur - 1e-12
    idx = np.flatnonzero(better)
    b, cost = b[:, idx], cost[idx]
    idx = np.flatnonzero(_clear(b, st, bf, fp, ip, hpad, bmax, wmax, bu, bv, ex, dyn, grids))
    b, cost = b[:, idx], cost[idx]
    n = b.shape[1]
    bx, by, byaw = np.ascontiguousarray(b[X]), np.ascontiguousarray(b[Y]), np.ascontiguousarray(b[YAW])
    h = informed_heuristic_kernel.admissible(bx, by, byaw, leg, st[1], st[2], st[6], True, adm[0], adm[1], adm[2], adm[3], adm[4],
                           adm[5], adm[6], adm[7], adm[8], adm[9], adm[10], adm[11], adm[12])
    sh = np.zeros(n)
    if ip[I_USE_GUIDE] and n:
        o = 1 - leg
        d_o, t_o = _guide_other(o, st[1], st[2], st[6], goal, gdist, ghead, fp, ip, gk)
        gv = guide_kernel.guide(bx, by, byaw, goal[leg, 1], goal[leg, 2], goal[leg, 6], gdist[leg], ghead[leg],
                           ip[I_USE_HEADING] != 0, fp[P_GUIDE_OX], fp[P_GUIDE_OY], fp[P_GUIDE_RES], d_o, t_o, True, gk)
        for i in range(n):
            sh[i] = max(gv[i] - h[i], 0.0)
    keys = np.empty(n + 1, np.int64)
    for i in range(n):
        keys[i] = np.int64(b[KEY, i])
    sl = int(st[0])
    if not at_goal(st, fp, goal):
        return keys[:n], cost, h, sh
    gl = 1 - sl
    cb = np.empty((ROWS, 1))
    cb[X, 0], cb[Y, 0], cb[Z, 0], cb[ROLL, 0] = goal[gl, 1], goal[gl, 2], goal[gl, 3], goal[gl, 4]
    cb[PITCH, 0], cb[YAW, 0], cb[SUP, 0], cb[UNK, 0], cb[INTR, 0] = goal[gl, 5], goal[gl, 6], goal[gl, 7], 0.0, -1.0
    _relative(cb, st[1], st[2], st[6], st[3], 1.0 if gl == 0 else -1.0)
    cb, ccost = _reach_and_cost(cb, False, st, bf, gl, fp, ip, costs, raster)
    if cb.shape[1] == 0 or not _clear(cb, st, bf, fp, ip, hpad, bmax, wmax, bu, bv, ex, dyn, grids)[0]:
        return keys[:n], cost, h, sh
    keys[n] = 2 * cpl
    return keys, np.append(cost, ccost[0]), np.append(h, 0.0), np.append(sh, 0.0)
