"""The search loop and the expansion of the stock plugins, compiled into one numba kernel.

``FusedSearch`` (fused.py) runs ARA* through ``improve`` when every plugin of the active set is one
that ``fused_model`` can express. The kernel computes what ``FootstepEnvironment`` and ``ARAStar`` compute
in Python (the same candidates, the same per-candidate rules and float arithmetic, the same heap order), so
both expand the same states and return the same plan, without a Python call per expansion. Every rule is
decided per candidate, so the kernel may run the cheap ones first and check the upper body and the swing
only for successors that would lower a g. Placements stay the terrain model's: the elevation model's compiled
``place_soles`` (or its flat floor) is called here; for any other terrain model the kernel returns the
unplaced cells and the driver places them through the plugin, then resumes.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from services.planner.placement import store_kernels as placement_kernels
from services.planner.plugins.elevation_place_kernel import place_soles
from services.planner.search.fused_expand import candidate_cells, expand
from services.planner.search.fused_layout import (
    C_DEFERRED,
    C_EXPANSIONS,
    C_HEAP,
    C_INCONS,
    C_LOOKUPS,
    C_MISSES,
    C_PARTIAL,
    C_PLACED,
    C_RECENT,
    C_SUCCESSORS,
    C_UNDEFER,
    CHUNK,
    DONE,
    F_EPS,
    F_PARTIAL_H,
    GROW,
    I_BINS,
    I_COARSE,
    I_FLAT,
    I_H,
    I_MAX_DEPTH,
    I_PLACE,
    I_REFINE,
    I_STAMP,
    I_START_KEY,
    I_USE_GUIDE,
    I_W,
    LIMIT,
    NEED,
    P_FLOOR_Z,
)
from services.planner.search.fused_state import at_goal, state_pose


@njit(cache=True, nogil=True)
def _less(hk, hh, hs, i, j):
    """Heap order: (key, h, state), as Python compares the tuples ARAStar pushes."""
    if hk[i] != hk[j]:
        return hk[i] < hk[j]
    if hh[i] != hh[j]:
        return hh[i] < hh[j]
    return hs[i] < hs[j]


@njit(cache=True, nogil=True)
def _swap(hk, hh, hs, i, j):
    hk[i], hk[j] = hk[j], hk[i]
    hh[i], hh[j] = hh[j], hh[i]
    hs[i], hs[j] = hs[j], hs[i]


@njit(cache=True, nogil=True)
def heap_push(hk, hh, hs, n, key, hv, s):
    """Push onto a heap of ``n`` entries (the arrays have room); returns the new size.

    Reference: heapq:heappush"""
    hk[n], hh[n], hs[n] = key, hv, s
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if not _less(hk, hh, hs, i, p):
            break
        _swap(hk, hh, hs, i, p)
        i = p
    return n + 1


@njit(cache=True, nogil=True)
def _sift_down(hk, hh, hs, i, n):
    """Move entry ``i`` down a heap of ``n`` entries to its place."""
    while True:
        a, c = 2 * i + 1, 2 * i + 2
        m = i
        if a < n and _less(hk, hh, hs, a, m):
            m = a
        if c < n and _less(hk, hh, hs, c, m):
            m = c
        if m == i:
            return
        _swap(hk, hh, hs, i, m)
        i = m


@njit(cache=True, nogil=True)
def heap_pop(hk, hh, hs, n):
    """Remove the smallest of ``n`` entries; returns the new size.

    Reference: heapq:heappop"""
    n -= 1
    hk[0], hh[0], hs[0] = hk[n], hh[n], hs[n]
    _sift_down(hk, hh, hs, 0, n)
    return n


@njit(cache=True, nogil=True)
def heapify(hk, hh, hs, n):
    """Order ``n`` entries into a heap.

    Reference: heapq:heapify"""
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(hk, hh, hs, i, n)


@njit(cache=True, nogil=True)
def coarse_key(s, ip):
    """The coarse cell of state ``s`` (``ip[I_COARSE]`` x ``ip[I_COARSE]`` lattice cells, one leg and yaw bin).

    Reference: services.planner.core.state:Lattice.coarse_key"""
    bins, w, h, f = ip[I_BINS], ip[I_W], ip[I_H], ip[I_COARSE]
    cpl = bins * w * h
    leg = s // cpl
    rest, ib = divmod(s - leg * cpl, bins)
    iy, ix = divmod(rest, w)
    return ((leg * ((h + f - 1) // f) + iy // f) * ((w + f - 1) // f) + ix // f) * bins + ib


@njit(cache=True, nogil=True)
def _undefer(ctl, iteration, closed, g1, hh, sh, use_shape, eps, hk, hv, hs, n, incons):
    """Move the states deferred in this iteration (in INCONS, not closed) back onto OPEN; returns the heap size.

    Deferring then stops for the rest of the iteration (``ctl[C_UNDEFER]``)."""
    ctl[C_UNDEFER] = iteration
    kept = 0
    for i in range(ctl[C_INCONS]):
        t = incons[i]
        if closed[t] == iteration:
            incons[kept] = t
            kept += 1
        else:
            g = g1[t] - 1.0
            kv = g + eps * (hh[t] + sh[t]) if use_shape else g + eps * hh[t]
            n = heap_push(hk, hv, hs, n, kv, hh[t], t)
    ctl[C_INCONS] = kept
    return n


@njit(cache=True, nogil=True)
def improve(ctl, fctl, iteration, shaped, chunk, max_expansions, g1, parent, hh, sh, depth, closed, coarse, hk, hv,
            hs, incons, recent, miss_k, miss_x, fp, ip, start, goal, prims, placed, dirty, values, costs, raster, hpad,
            bmax, wmax, bu, bv, bu0, bv0, exs, dyn, grids, adm, gdist, ghead, gk, pbuf, puv, puvr, pk, pholes, prim):
    """ARA*'s ImprovePath (the inner loop of ``ARAStar.run``) for up to ``chunk`` expansions.

    Returns DONE (no open state can improve the goal), CHUNK (``chunk`` expansions made), NEED (the next
    expansion meets unplaced cells: ``ctl[C_MISSES]`` of them are in ``miss_k``/``miss_x``), GROW (the heap or
    INCONS buffer is full) or LIMIT (``max_expansions`` reached). With ``ip[I_PLACE]`` (the elevation terrain
    model) it places unplaced cells itself with that plugin's compiled ``place_soles`` (``pbuf`` to ``prim``),
    with ``ip[I_FLAT]`` on its flat floor, and never returns NEED. While epsilon > 1 it expands one state per
    coarse cell (``coarse_key``; ``coarse`` holds the iteration that expanded one): the others go to INCONS
    (``ctl[C_DEFERRED]`` counts them), and back onto OPEN should OPEN run dry (``_undefer``). A state at the goal,
    from which the closing step is tried, is never deferred.

    Reference: services.planner.search.ara_star:ARAStar._improve"""
    goal_key = g1.size - 1
    eps = fctl[F_EPS]
    n = ctl[C_HEAP]
    made = 0
    room = prims.shape[0] + 2
    use_shape = shaped and ip[I_USE_GUIDE] != 0
    while True:
        defer = ip[I_COARSE] > 1 and eps > 1.0 and ctl[C_UNDEFER] != iteration
        if n == 0 and defer and ctl[C_INCONS]:
            if ctl[C_INCONS] + room > hk.size:
                ctl[C_HEAP] = n
                return GROW
            n = _undefer(ctl, iteration, closed, g1, hh, sh, use_shape, eps, hk, hv, hs, n, incons)
            continue
        if n == 0:
            ctl[C_HEAP] = n
            return DONE
        g_goal = g1[goal_key] - 1.0 if g1[goal_key] > 0 else np.inf
        if g_goal <= hk[0] + 1e-12:
            ctl[C_HEAP] = n
            return DONE
        if made >= chunk:
            ctl[C_HEAP] = n
            return CHUNK
        if n + room > hk.size or ctl[C_INCONS] + room > incons.size:
            ctl[C_HEAP] = n
            return GROW
        key, h_s, s = hk[0], hv[0], hs[0]
        if closed[s] == iteration:
            n = heap_pop(hk, hv, hs, n)
            continue
        gs = g1[s] - 1.0
        if key > gs + eps * (hh[s] + (sh[s] if shaped else 0.0)) + 1e-9:
            n = heap_pop(hk, hv, hs, n)
            continue
        cs = -1
        if defer and s != goal_key and not at_goal(state_pose(s, fp, ip, start, values), fp, goal):
            cs = coarse_key(s, ip)
        if cs >= 0 and coarse[cs] == iteration:
            n = heap_pop(hk, hv, hs, n)
            incons[ctl[C_INCONS]] = s
            ctl[C_INCONS] += 1
            ctl[C_DEFERRED] += 1
            continue
        if max_expansions and ctl[C_EXPANSIONS] >= max_expansions:
            ctl[C_HEAP] = n
            return LIMIT
        if s == goal_key:
            n = heap_pop(hk, hv, hs, n)
            closed[s] = iteration
            ctl[C_EXPANSIONS] += 1
            made += 1
            continue
        st = state_pose(s, fp, ip, start, values)
        m, ck, x, y, yaw, wk, todo = candidate_cells(st, 1 - int(st[0]), fp, ip, prims, placed, dirty)
        n_miss = 0
        for i in range(wk.size):
            if todo[i]:
                miss_k[n_miss] = wk[i]
                miss_x[0, n_miss], miss_x[1, n_miss], miss_x[2, n_miss] = x[i], y[i], yaw[i]
                n_miss += 1
        if n_miss and (ip[I_FLAT] or ip[I_PLACE]):
            keys = miss_k[:n_miss]
            if ip[I_FLAT]:  # the terrain model's flat floor (2D mode, or no map): ``flat_placement``
                zero, one = np.zeros(n_miss), np.ones(n_miss)
                placement_kernels.put(values, placed, keys, ip[I_STAMP], np.full(n_miss, fp[P_FLOOR_Z]),
                                      np.ones(n_miss, np.bool_), zero, zero, one, zero, -one)
            else:
                out, valid = place_soles(pbuf, miss_x[0, :n_miss], miss_x[1, :n_miss], miss_x[2, :n_miss], puv,
                                         puvr, ip[I_REFINE] != 0, pk[0], pk[1], pk[2], pk[3], pk[4], pk[5], pholes,
                                         prim)
                placement_kernels.put(values, placed, keys, ip[I_STAMP], out[0], valid, out[1], out[2], out[3],
                                      out[4], out[5])
            ctl[C_PLACED] += n_miss
        elif n_miss:
            ctl[C_MISSES] = n_miss
            ctl[C_HEAP] = n
            return NEED
        n = heap_pop(hk, hv, hs, n)
        closed[s] = iteration
        if cs >= 0:
            coarse[cs] = iteration
        ctl[C_EXPANSIONS] += 1
        made += 1
        recent[ctl[C_RECENT] % recent.size] = s
        ctl[C_RECENT] += 1
        if h_s < fctl[F_PARTIAL_H]:
            ctl[C_PARTIAL] = s
            fctl[F_PARTIAL_H] = h_s
        d = depth[s]
        bf = state_pose(parent[s], fp, ip, start, values)
        first = s == ip[I_START_KEY]  # the start stance's steps: the upper body's box bare, the body's box left out
        succ, cost, hsucc, ssucc = expand(st, bf, d, gs, g1, ck, x, y, yaw, wk, fp, ip, goal, values, costs, raster,
                                           hpad, bmax, wmax, bu0 if first else bu, bv0 if first else bv,
                                           exs[1] if first else exs[0], dyn, grids, adm, gdist, ghead, gk)
        ctl[C_SUCCESSORS] += m
        ctl[C_LOOKUPS] += wk.size
        if ip[I_MAX_DEPTH] and d + 1 > ip[I_MAX_DEPTH]:
            continue
        for i in range(succ.size):
            t = succ[i]
            newg = gs + cost[i]
            cur = g1[t]
            if not (cur == 0.0 or newg + 1.0 < cur - 1e-12):
                continue
            g1[t] = newg + 1.0
            parent[t] = s
            hh[t] = hsucc[i]
            sh[t] = ssucc[i]
            depth[t] = d + 1
            if closed[t] == iteration:
                incons[ctl[C_INCONS]] = t
                ctl[C_INCONS] += 1
                continue
            kv = newg + eps * (hsucc[i] + ssucc[i]) if use_shape else newg + eps * hsucc[i]
            n = heap_push(hk, hv, hs, n, kv, hsucc[i], t)
