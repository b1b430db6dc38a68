"""The informed heuristic's step count from step tables: which tables a request gets, the count they give for a
placed foot and its stance, and the tables' counts packed for ``informed_heuristic_kernel.admissible``."""
from __future__ import annotations

import math

import numpy as np

from common.model.geometry import wrap_angle
from services.planner.core.plugin_types import PlanningContext
from services.planner.core.state import FootPose, other
from services.planner.heuristic.step_table import StepSet, StepTable, TableSpec, lattice_class
from services.planner.heuristic.table_cache import close_bins, covering_table, goal_bins, step_table

_FLATS: dict[str, tuple] = {}  # the kernel's counts of the last request's tables, concatenated (reused while they are)


class StepTableBound:
    """Mixed into ``InformedHeuristic``, whose ``configure`` and ``prepare`` set what these methods read."""

    def _prepare_tables(self, ctx: PlanningContext, steps: StepSet) -> None:
        """The coarse table and, per goal foot, a lattice table, never computed inside a request: for the
        parameter set's own goal tolerance the first prepare (the load's warm-up) builds the coarse tables of a
        goal on a yaw bin and of one half a bin off it, and the lattice table of a goal yaw a quarter turn from +x
        (it serves goal yaws within about 0.47 bins of one); a request takes its own from memory or disk, or one
        with a larger goal region (``covering_table``: the half-bin one covers every goal yaw), or none."""
        lat, cache_dir = ctx.lattice, ctx.cache.get("cache_dir")
        bins = lat.bins
        tol = (round(self.tol_xy, 4), round(self.tol_yaw, 4))
        own = (round(max(self._params.get_float("goal_tolerance/xy", 0.05), 0.75 * lat.cell), 4),
               round(max(self._params.get_float("goal_tolerance/yaw", 0.1), 0.51 * lat.bin_size), 4))

        # a finer lattice gets a smaller lattice table: at most ``table/lattice_cells`` cells and bins per leg layer
        radius = round(min(self.lattice_radius, 0.5 * lat.cell * math.sqrt(self.lattice_cells / bins)), 3)

        def specs(feet, lattice_class_: int | None) -> TableSpec:
            gb, cb = goal_bins(feet, bins, self.tol_yaw), close_bins(feet, bins, steps.yaw_lo, steps.yaw_hi)
            if lattice_class_ is None:
                return TableSpec(steps, *tol, self.table_res, bins, self.table_radius, gb, close_bins=cb)
            return TableSpec(steps, *tol, lat.cell, bins, radius, gb, True, lattice_class_, cb)
        if tol == own:
            for yaw in (0.0, 0.5 * lat.bin_size):
                feet = (FootPose(0, 0.0, 0.0, yaw=yaw), FootPose(1, 0.0, 0.0, yaw=yaw))
                step_table(specs(feet, None), cache_dir)
                if self.use_lattice and yaw == 0.0:
                    step_table(specs(feet, 0), cache_dir)

        def find(spec: TableSpec) -> StepTable | None:
            return step_table(spec, cache_dir, compute=False) or covering_table(spec)
        self.table = find(specs(self.goal_feet, None))
        if self.use_lattice:
            out = []
            for target, g in enumerate(self.goal_feet):
                goal_class, q = lattice_class(g.yaw, bins, target == 1)
                tab = find(specs(self.goal_feet, goal_class))
                out.append((tab, q) if tab is not None else None)
            self.lattice_tables = tuple(out)

    def steps(self, leg: int, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, sx: float, sy: float, syaw: float,
              d_foot: np.ndarray, t_foot: np.ndarray, d_stance: float, t_stance: float,
              has_stance: bool = True) -> np.ndarray:
        """Lower bound on the steps left after placing a foot of ``leg`` at (x, y, yaw), the other foot standing
        at (sx, sy, syaw) (placed one step before; ``has_stance`` False: unknown)."""
        own = np.maximum(np.ceil(np.minimum(d_foot, 1e6) / self.swing_reach - 1e-9),
                         np.ceil(t_foot / self.own_turn - 1e-9))
        d_stance = min(d_stance, 1e6)
        other_own = max(math.ceil(d_stance / self.swing_reach - 1e-9), math.ceil(t_stance / self.swing_turn - 1e-9))
        n = np.maximum(np.maximum(2 * own, 2 * other_own - 1), 1.0)
        if self.table is not None:
            v_own, v_other = self._table_steps(leg, x, y, yaw)
            if has_stance:
                # the stance was placed one step before: what it still needs, less that step
                s_own, s_other = self._table_steps(other(leg), np.array([sx]), np.array([sy]), np.array([syaw]))
                v_own = np.maximum(v_own, s_other[0] - 1.0)
                v_other = np.maximum(v_other, s_own[0] - 1.0)
            n = np.maximum(n, finish_steps(v_own, v_other))
        return n

    def _table_steps(self, leg: int, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Table steps until a foot of ``leg``, and until one of the other leg, stands on its goal foot, from a
        foot of ``leg`` just placed at (x, y, yaw): the larger of the coarse and the lattice table's counts."""
        out = []
        b = 2 * math.pi / self.table.spec.bins
        for target in (leg, other(leg)):
            g = self.goal_feet[target]
            gyaw = round(g.yaw / b) * b  # the table's frame: the goal foot's yaw bin
            c, s = math.cos(gyaw), math.sin(gyaw)
            dx, dy = x - g.x, y - g.y
            mirror = 1.0 if target == 0 else -1.0  # a right target is looked up mirrored, as a left one
            rx, ry, ryaw = c * dx + s * dy, mirror * (-s * dx + c * dy), mirror * (yaw - gyaw)
            v = self.table.steps_to(rx, ry, ryaw, target == leg)
            lt = self.lattice_tables[target]
            if lt is not None:
                tab, q = lt
                sp = tab.spec
                floor = np.ceil(np.maximum(np.maximum(np.hypot(dx, dy) - sp.tol_xy, 0.0) / tab.reach,
                                           (np.abs(wrap_angle(yaw - gyaw)) - sp.tol_yaw - tab.bin / 2) / tab.turn) - 1e-9)
                v = np.maximum(v, tab.lattice_steps(x, y, yaw, g.x, g.y, q, target == 1, target == leg, floor))
            out.append(v)
        return out[0], out[1]

    def _flat_with_lattice(self) -> tuple[np.ndarray, np.ndarray]:
        """The coarse table's counts followed by the goal feet's lattice tables' (one copy per combination of
        tables, the last one kept), and per goal foot the 13 numbers ``informed_heuristic_kernel._lattice_steps`` reads (use 0:
        none)."""
        lats = [lt[0] if lt is not None else None for lt in self.lattice_tables]
        hit = _FLATS.get("last")
        if hit is None or hit[0] is not self.table or any(a is not b for a, b in zip(hit[1], lats)):
            parts, offsets, at = [self.table.flat], {}, self.table.flat.size
            for t in lats:
                if t is not None and id(t) not in offsets:
                    offsets[id(t)] = at
                    parts.append(t.flat)
                    at += t.flat.size
            hit = (self.table, lats, np.concatenate(parts), offsets)
            _FLATS["last"] = hit
        _, _, flat, offsets = hit
        args = []
        for lt in self.lattice_tables:
            if lt is None:
                args.append(np.zeros(13))
                continue
            t, q = lt
            sp = t.spec
            args.append(np.array([1.0, t.counts.shape[1], t.half, sp.res, sp.bins, sp.tol_xy, sp.tol_yaw, t.reach,
                                  t.turn, t.edge, t.back, q, offsets[id(t)]], np.float64))
        return flat, np.concatenate(args)


def finish_steps(v_own: np.ndarray, v_other: np.ndarray) -> np.ndarray:
    """Steps still needed when each leg's foot needs at least v steps to stand on its goal foot: both must, and
    the foot standing when the closing step moves the other stood there one step before the end."""
    return np.maximum(np.maximum(v_own, v_other), np.minimum(v_own, v_other) + 1.0)
