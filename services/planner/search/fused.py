"""ARA* with the compiled kernel: ``ARAStar``'s epsilon schedule and bound, its inner loop in ``fused_kernel``.

OPEN is three arrays kept as a binary heap in (key, h, state) order, the order Python gives the tuples
``ARAStar`` pushes, so both expand the same states in the same order. The kernel runs a chunk of expansions
per call (sized to take about ``SLICE`` seconds); between calls this driver checks the deadline and cancel,
reports progress and places the cells the kernel asked for through the terrain model plugin.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from services.planner.core.lazy_array import lazy_zeros
from services.planner.search import fused_kernel as fk
from services.planner.search import fused_layout as lay
from services.planner.search.ara_star import ARAStar, SearchLimits
from services.planner.search.fused_model import FusedModel

SLICE = 0.005  # seconds per kernel call: the grain of deadline, cancel and progress


class FusedSearch(ARAStar):
    """``ARAStar`` over a ``FootstepEnvironment`` whose plugins ``fused_model`` expressed as ``model``."""

    def __init__(self, env: Any, model: FusedModel, limits: SearchLimits, cancel: threading.Event | None = None,
                 on_solution: Callable[[list[int], float, float], None] | None = None,
                 on_progress: Callable[[dict], None] | None = None,
                 recent_pose: Callable[[np.ndarray], np.ndarray] | None = None):
        super().__init__(env, limits, cancel, on_solution, on_progress, recent_pose)
        self.model = model
        self.ctl = np.zeros(lay.CTL_SIZE, np.int64)
        self.placed_by_python = 0
        self.fctl = np.zeros(2)
        n = model.prims.shape[0]
        self.miss_k = np.empty(n, np.int64)
        self.miss_x = np.empty((3, n))
        self.kernel_time = 0.0
        self.chunk = 64
        factor = int(model.ip[lay.I_COARSE])
        self.coarse = lazy_zeros(env.lat.coarse_size(factor) if factor > 1 else 1, np.int32)

    def _begin(self, key: float, h: float, state: int) -> None:
        self.computed_before = self.env.cache.computed
        cap = 1 << 14
        self.hk, self.hv, self.hs = np.empty(cap), np.empty(cap), np.empty(cap, np.int64)
        self.incons_buf = np.empty(cap, np.int64)
        self.ctl[lay.C_HEAP] = fk.heap_push(self.hk, self.hv, self.hs, 0, key, h, state)
        self.ctl[lay.C_PARTIAL] = state
        self.fctl[lay.F_PARTIAL_H] = h

    def _open_states(self, iteration: int) -> np.ndarray:
        states = self.hs[:self.ctl[lay.C_HEAP]]
        return np.unique(np.concatenate([states[self.closed[states] != iteration],
                                         self.incons_buf[:self.ctl[lay.C_INCONS]]]))

    def _reopen(self, keys: np.ndarray, hs: np.ndarray, states: np.ndarray) -> None:
        n = len(states)
        self._grow(n + self.model.prims.shape[0] + 2)
        self.hk[:n], self.hv[:n], self.hs[:n] = keys, hs, states
        fk.heapify(self.hk, self.hv, self.hs, n)
        self.ctl[lay.C_HEAP] = n
        self.ctl[lay.C_INCONS] = 0

    def _grow(self, need: int) -> None:
        """Room for ``need`` heap entries, one more expansion's successors, and the INCONS states (the deferred
        among them go back onto OPEN when it runs dry), doubling."""
        room = self.model.prims.shape[0] + 2
        need = max(need, self.ctl[lay.C_HEAP] + room, self.ctl[lay.C_INCONS] + room)
        if self.hk.size < need:
            cap = 2 * max(need, self.hk.size)
            for name in ("hk", "hv", "hs"):
                old = getattr(self, name)
                new = np.empty(cap, old.dtype)
                new[:old.size] = old
                setattr(self, name, new)
        if self.incons_buf.size < self.ctl[lay.C_INCONS] + room:
            new = np.empty(2 * self.incons_buf.size, np.int64)
            new[:self.incons_buf.size] = self.incons_buf
            self.incons_buf = new

    def _place_misses(self) -> None:
        """Place the cells the kernel asked for (through the terrain model plugin) and store them."""
        env, n = self.env, int(self.ctl[lay.C_MISSES])
        keys, first = np.unique(self.miss_k[:n], return_index=True)
        x, y, yaw = (np.ascontiguousarray(self.miss_x[i, first]) for i in range(3))
        t0 = time.perf_counter()
        env.cache.place(keys, x, y, yaw)
        env.timer.add(env.p.terrain.name, time.perf_counter() - t0)
        self.placed_by_python += len(keys)

    def _improve(self, eps: float, shaped: bool, iteration: int, best_cost: float) -> str | None:
        lim, env, ctl = self.limits, self.env, self.ctl
        self.fctl[lay.F_EPS] = eps
        cache = env.cache
        args = self.model.args(cache.placed, cache.dirty, cache.values)
        try:
            while True:
                t0 = time.perf_counter()
                r = fk.improve(ctl, self.fctl, iteration, shaped, self.chunk, int(lim.max_expansions), self.g1,
                               self.parent, self.h, self.shape, self.depth, self.closed, self.coarse, self.hk,
                               self.hv, self.hs, self.incons_buf, self.recent, self.miss_k, self.miss_x, *args)
                now = time.perf_counter()
                self.kernel_time += now - t0
                if r == lay.CHUNK:  # the next chunk sized to take SLICE seconds at this chunk's pace
                    self.chunk = int(min(max(self.chunk * SLICE / max(now - t0, 1e-6), 16), 8192))
                if r == lay.DONE:
                    return None
                if r == lay.LIMIT:
                    return "expansions"
                if r == lay.NEED:
                    self._place_misses()
                    now = time.perf_counter()
                elif r == lay.GROW:
                    self._grow(0)
                if now > self.deadline:
                    return "timeout"
                if self.cancel is not None and self.cancel.is_set():
                    return "cancelled"
                if self.on_progress is not None and now >= self.next_progress:
                    self._sync()
                    self.next_progress = now + lim.progress_period
                    self.on_progress(self._progress(eps, best_cost, now - self.t0))
        finally:
            self._sync()

    def _sync(self) -> None:
        """Counters the kernel keeps, where ``ARAStar`` and the environment keep them."""
        ctl = self.ctl
        self.expansions = int(ctl[lay.C_EXPANSIONS])
        self.deferred = int(ctl[lay.C_DEFERRED])
        self.n_recent = int(ctl[lay.C_RECENT])
        self.best_partial, self.best_partial_h = int(ctl[lay.C_PARTIAL]), float(self.fctl[lay.F_PARTIAL_H])
        self.env.successors = int(ctl[lay.C_SUCCESSORS])
        cache = self.env.cache
        cache.computed = self.computed_before + self.placed_by_python + int(ctl[lay.C_PLACED])
        cache.reused = max(int(ctl[lay.C_LOOKUPS]) - (cache.computed - self.computed_before), 0)
