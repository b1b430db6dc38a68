"""Step tables held in memory: loaded from the cache directory, computed, or derived from a wider one in memory;
and the goal and closing yaw bins that key them."""
from __future__ import annotations

import math
from pathlib import Path

from scipy.ndimage import minimum_filter1d

from services.planner.heuristic.step_table import StepTable, TableSpec

_TABLES: dict[TableSpec, StepTable] = {}
_TABLES_MAX = 16


def step_table(spec: TableSpec, cache_dir: Path | None, compute: bool = True) -> StepTable | None:
    """The step table of ``spec``: from memory (keyed by the spec itself: hashing its JSON costs every request
    half a millisecond), from ``cache_dir``, or computed (a few seconds, once per step set; None when not
    ``compute``)."""
    key = spec
    tab = _TABLES.get(key)
    if tab is None:
        tab = StepTable.load_or_compute(spec, cache_dir, compute)
        if tab is None:
            return None
        while len(_TABLES) >= _TABLES_MAX:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[key] = tab
    return tab


def covering_table(spec: TableSpec) -> StepTable | None:
    """``spec``'s table derived from one in memory of the same geometry whose goal yaws contain ``spec``'s
    (goal and closing bins), built in a fraction of a second: it counts steps into a region containing
    ``spec``'s, so never more. A smaller goal tolerance t than ``spec``'s T is widened by a minimum over
    target shifts: the disc of radius T is covered by discs of radius t centred within T - t of the goal (a
    lattice table's, of a lattice cell within T - t + sqrt(2) cells; a coarse table's, of a cell within
    T - t + 1 cell per axis), and a target shifted by c counts at p what the table holds at p - c (cells
    beyond the table count 0). The result carries ``spec`` itself, so its distance and turn floor is the
    request's."""
    best = None
    for other_spec, tab in _TABLES.items():
        if (other_spec.steps, other_spec.res, other_spec.bins, other_spec.radius, other_spec.lattice,
                other_spec.goal_class) != (spec.steps, spec.res, spec.bins, spec.radius, spec.lattice, spec.goal_class):
            continue
        # the closing turns a table counts are its whole-bin turns plus close_bins (None: none more)
        wider = spec.close_bins is None or (other_spec.close_bins is not None and other_spec.close_bins[0]
                                            <= spec.close_bins[0] and other_spec.close_bins[1] >= spec.close_bins[1])
        if wider and other_spec.goal_bins[0] <= spec.goal_bins[0] and other_spec.goal_bins[1] >= spec.goal_bins[1]:
            # the smallest tolerance at least spec's, else the largest below it (the least widening)
            t = other_spec.tol_xy
            score = (1, -t) if t >= spec.tol_xy else (0, t)
            if best is None or score > best[0]:
                best = (score, tab)
    if best is None:
        return None
    best = best[1]
    counts = best.counts
    grow = spec.tol_xy - best.spec.tol_xy
    if grow > 0:
        half = int(math.ceil(grow / spec.res + (math.sqrt(2.0) if spec.lattice else 1.0) - 1e-9))
        for axis in (1, 2):
            counts = minimum_filter1d(counts, 2 * half + 1, axis=axis, mode="constant", cval=0)
    tab = StepTable(spec, counts)
    while len(_TABLES) >= _TABLES_MAX:
        _TABLES.pop(next(iter(_TABLES)))
    _TABLES[spec] = tab
    return tab


def goal_bins(goal_feet, bins: int, tol_yaw: float) -> tuple[int, int]:
    """The yaw bins, counted from each goal foot's own bin (the right one mirrored), within ``tol_yaw`` of its
    exact yaw: where the table's walk may end (one range for both feet, so one table serves both)."""
    b = 2 * math.pi / bins
    ks = []
    for g in goal_feet:
        off = g.yaw - round(g.yaw / b) * b
        off = off if g.leg == 0 else -off
        ks += [k for k in range(-bins // 2, bins // 2 + 1) if abs(k * b - off) <= tol_yaw + 1e-9]
    return (min(ks), max(ks)) if ks else (0, 0)


def close_bins(goal_feet, bins: int, yaw_lo: float, yaw_hi: float) -> tuple[int, int]:
    """The whole-bin turns m of a closing step onto a goal foot (the right one mirrored), from a stance on a bin:
    it turns m bins plus the goal yaw's offset from its bin, within [yaw_lo, yaw_hi]."""
    b = 2 * math.pi / bins
    ms = []
    for g in goal_feet:
        off = g.yaw - round(g.yaw / b) * b
        off = off if g.leg == 0 else -off
        ms += [math.ceil((yaw_lo - off) / b - 1e-9), math.floor((yaw_hi - off) / b + 1e-9)]
    return min(ms), max(ms)
