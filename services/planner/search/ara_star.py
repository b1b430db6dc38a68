"""ARA*: anytime repairing A* over dense integer state keys, with budgets, cancel and callbacks.

The environment owns the graph: ``expand(state, parent, depth)`` returns successor keys, edge costs and
their heuristic values as arrays. Keys index flat arrays (g, parent, h, depth, closed stamp) allocated
zeroed (lazily paged by the OS), so only touched states cost memory. The search tree is kept between
epsilon iterations; states improved while closed wait in INCONS, as in Likhachev et al. (2003).

While epsilon > 1 an environment with a ``defer_factor`` above 1 has one state expanded per coarse cell
(``coarse_key``, -1: never deferred): a state whose coarse cell already had one expanded in the iteration waits
in INCONS instead, so the inflated iterations do not flood every fine pose of a region the heuristic cannot tell
apart (should OPEN run dry first, they go back onto it). Deferred states are open states: the measured bound counts them, and the
iteration at epsilon 1, which defers nothing, searches them as A* does.
"""
from __future__ import annotations

import heapq
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from services.planner.core.lazy_array import lazy_zeros


class Environment(Protocol):
    size: int

    def expand(self, state: int, parent: int, depth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Successor keys (int64; ``size`` is the goal), edge costs, successor heuristics (admissible part) and
        shaping terms (None: none), which order the search only while epsilon > 1."""


@dataclass
class SearchLimits:
    """Budgets of one search: ``max_time`` seconds (0 or less: none left, it stops at once; ``inf``: no limit),
    or until ``deadline`` (a ``time.perf_counter()`` value) when one is given, whichever comes first."""

    max_time: float = 2.0
    max_expansions: int = 0
    max_depth: int = 0
    first_solution_only: bool = False
    initial_epsilon: float = 8.0
    decrease_epsilon: float = 1.0
    progress_period: float = 0.1
    deadline: float | None = None


@dataclass
class SearchResult:
    path: list[int] | None
    cost: float
    epsilon: float
    status: str
    expansions: int
    time_to_first_solution: float | None
    elapsed: float
    solutions: int
    best_partial: list[int] | None = None
    epsilon_times: list[tuple[float, float, float]] = field(default_factory=list)
    started_at: float = 0.0
    deferred: int = 0


def measured_bound(g_goal: float, states: np.ndarray, g1: np.ndarray, hh: np.ndarray) -> tuple[np.ndarray, float]:
    """(f of the open and inconsistent ``states``, the bound g(goal) / min f on how far the plan can be above the
    optimum). Every cheaper path passes through OPEN or INCONS with an f below g(goal) (any expansion order, any
    admissible heuristic, consistent or not); epsilon itself bounds nothing once a shaping term or an
    inconsistent heuristic ordered the iteration."""
    open_f = (g1[states] - 1.0) + hh[states]
    if not len(states):
        return open_f, 1.0
    return open_f, g_goal / max(float(open_f.min()), 1e-12)


def next_epsilon(eps: float, lim: SearchLimits, bound: float) -> float:
    return max(1.0, min(eps - lim.decrease_epsilon, bound))


def reopen_keys(open_f: np.ndarray, states: np.ndarray, hh: np.ndarray, sh: np.ndarray, eps: float,
                shaped: bool) -> np.ndarray:
    """Heap keys of the states carried into the next iteration, at its epsilon."""
    return open_f + (eps - 1.0) * hh[states] + (eps * sh[states] if shaped else 0.0)


class ARAStar:
    """Anytime search from one start key to the environment's goal key."""

    RECENT = 256

    def __init__(self, env: Environment, limits: SearchLimits, cancel: threading.Event | None = None,
                 on_solution: Callable[[list[int], float, float], None] | None = None,
                 on_progress: Callable[[dict], None] | None = None,
                 recent_pose: Callable[[np.ndarray], np.ndarray] | None = None):
        self.env = env
        self.limits = limits
        self.cancel = cancel
        self.on_solution = on_solution
        self.on_progress = on_progress
        self.recent_pose = recent_pose
        n = env.size + 1
        self.goal = env.size
        # zero-allocated without huge pages, so only touched 4 KiB pages cost memory; kept narrow, since a far
        # goal's region has tens of millions of states and every first touch of a page is a page fault
        self.g1 = lazy_zeros(n, np.float64)
        self.parent = lazy_zeros(n, np.int32 if n < 2**31 - 1 else np.int64)
        self.h = lazy_zeros(n, np.float64)
        self.shape = lazy_zeros(n, np.float64)
        self.depth = lazy_zeros(n, np.int32)
        self.closed = lazy_zeros(n, np.int32)
        self.recent = np.zeros(self.RECENT, np.int64)
        self.n_recent = 0
        self.expansions = 0
        # while epsilon > 1, one expansion per coarse cell (``defer_factor``); the rest wait in INCONS
        factor = getattr(env, "defer_factor", None)
        self.defer = int(factor()) if callable(factor) else 1
        self.coarse_iteration, self.coarse_done, self.undeferred = 0, set(), False
        self.deferred = 0

    def g(self, s: int) -> float:
        v = self.g1[s]
        return v - 1.0 if v > 0 else float("inf")

    def path_to(self, s: int) -> list[int]:
        out = [s]
        while self.parent[s] >= 0 and len(out) <= self.env.size:
            s = int(self.parent[s])
            out.append(s)
        return out[::-1]

    def run(self, start: int, start_parent: int, start_h: float, start_shape: float = 0.0) -> SearchResult:
        lim = self.limits
        t0 = time.perf_counter()
        deadline = t0 + max(lim.max_time, 0.0)
        if lim.deadline is not None:
            deadline = min(deadline, lim.deadline)
        eps = max(1.0, lim.initial_epsilon)
        self.g1[start] = 1.0
        self.parent[start] = start_parent
        self.h[start] = start_h
        self.shape[start] = start_shape
        shaped = eps > 1.0
        self._begin(eps * (start_h + (start_shape if shaped else 0.0)), start_h, start)
        self.best_partial, self.best_partial_h = start, start_h
        self.t0, self.deadline, self.next_progress = t0, deadline, t0 + lim.progress_period
        iteration = 1
        status = "exhausted"
        first: float | None = None
        best_path, best_cost, best_eps, solutions = None, float("inf"), float("nan"), 0
        eps_times: list[tuple[float, float, float]] = []
        g1, hh, sh, goal = self.g1, self.h, self.shape, self.goal
        while True:
            status = self._improve(eps, shaped, iteration, best_cost) or status
            g_goal = g1[goal] - 1.0 if g1[goal] > 0 else float("inf")
            completed = status not in ("timeout", "cancelled", "expansions")
            if np.isfinite(g_goal) and (g_goal < best_cost - 1e-9 or best_path is None):
                best_path, best_cost = self.path_to(goal), g_goal
                solutions += 1
                if first is None:
                    first = time.perf_counter() - t0
            if np.isfinite(g_goal) and completed:
                best_eps = eps
                if self.on_solution is not None and solutions and (not eps_times or best_cost < eps_times[-1][2]):
                    self.on_solution(best_path, best_cost, eps)
            if status in ("timeout", "cancelled", "expansions"):
                break
            if not np.isfinite(g_goal):
                status = "exhausted"
                break
            states = self._open_states(iteration)
            open_f, bound = measured_bound(g_goal, states, g1, hh)
            proven = bound <= 1.0 + 1e-9
            best_eps = 1.0 if proven else float(bound)
            eps_times.append((best_eps, time.perf_counter() - t0, best_cost))
            if proven or lim.first_solution_only:
                status = "optimal" if proven else "first_solution"
                break
            eps = next_epsilon(eps, lim, bound)
            shaped = eps > 1.0
            iteration += 1
            self._reopen(reopen_keys(open_f, states, hh, sh, eps, shaped), hh[states], states)
            if time.perf_counter() > deadline:
                status = "timeout"
                break
        return SearchResult(path=best_path, cost=best_cost, epsilon=best_eps, status=status,
                            expansions=self.expansions, time_to_first_solution=first,
                            elapsed=time.perf_counter() - t0, solutions=solutions,
                            best_partial=self.path_to(self.best_partial) if best_path is None else None,
                            epsilon_times=eps_times, started_at=t0, deferred=self.deferred)

    def _begin(self, key: float, h: float, state: int) -> None:
        """OPEN holds the start alone; INCONS is empty."""
        self.heap: list[tuple[float, float, int]] = [(key, h, state)]
        self.incons: set[int] = set()

    def _open_states(self, iteration: int) -> np.ndarray:
        """The distinct states of OPEN (not closed in this iteration) and INCONS."""
        states = np.fromiter((sv for _, _, sv in self.heap), np.int64, len(self.heap))
        return np.unique(np.concatenate([states[self.closed[states] != iteration],
                                         np.fromiter(self.incons, np.int64, len(self.incons))]))

    def _reopen(self, keys: np.ndarray, hs: np.ndarray, states: np.ndarray) -> None:
        """OPEN for the next iteration: ``states`` under their new keys; INCONS emptied."""
        self.heap = list(zip(keys.tolist(), hs.tolist(), states.tolist()))
        heapq.heapify(self.heap)
        self.incons = set()

    def _improve(self, eps: float, shaped: bool, iteration: int, best_cost: float) -> str | None:
        """Expand until no open state can improve the goal (None), or until the deadline, a cancel or the
        expansion budget stops the search (its status)."""
        lim, heap, incons = self.limits, self.heap, self.incons
        g1, hh, closed, depth, parent, sh = self.g1, self.h, self.closed, self.depth, self.parent, self.shape
        goal, deadline = self.goal, self.deadline
        factor = self.defer if eps > 1.0 else 1
        if self.coarse_iteration != iteration:
            self.coarse_iteration, self.coarse_done, self.undeferred = iteration, set(), False
        while True:
            if not heap and factor > 1 and not self.undeferred:
                self._undefer(eps, shaped, iteration)
                continue
            if not heap:
                return None
            g_goal = g1[goal] - 1.0 if g1[goal] > 0 else float("inf")
            if g_goal <= heap[0][0] + 1e-12:
                return None
            key, h_s, s = heapq.heappop(heap)
            if closed[s] == iteration:
                continue
            gs = g1[s] - 1.0
            if key > gs + eps * (hh[s] + (sh[s] if shaped else 0.0)) + 1e-9:
                continue
            cs = self.env.coarse_key(s, factor) if factor > 1 and not self.undeferred and s != goal else -1
            if cs >= 0 and cs in self.coarse_done:
                incons.add(s)
                self.deferred += 1
                continue
            closed[s] = iteration
            if cs >= 0:
                self.coarse_done.add(cs)
            now = time.perf_counter()
            if now > deadline:
                heapq.heappush(heap, (key, h_s, s))
                closed[s] = 0
                return "timeout"
            if self.cancel is not None and self.cancel.is_set():
                return "cancelled"
            if lim.max_expansions and self.expansions >= lim.max_expansions:
                return "expansions"
            self.expansions += 1
            self.recent[self.n_recent % self.RECENT] = s
            self.n_recent += 1
            if h_s < self.best_partial_h and s != goal:
                self.best_partial, self.best_partial_h = s, h_s
            d = int(depth[s])
            out = self.env.expand(s, int(parent[s]), d)
            succ, cost, hsucc = out[0], out[1], out[2]
            ssucc = out[3] if len(out) > 3 else None
            if lim.max_depth and d + 1 > lim.max_depth:
                succ = succ[:0]
            if len(succ):
                newg = gs + cost
                cur = g1[succ]
                better = (cur == 0.0) | (newg + 1.0 < cur - 1e-12)
                if better.any():
                    if not better.all():
                        succ, newg, hsucc = succ[better], newg[better], hsucc[better]
                        ssucc = ssucc[better] if ssucc is not None else None
                    g1[succ] = newg + 1.0
                    parent[succ] = s
                    hh[succ] = hsucc
                    if ssucc is not None:
                        sh[succ] = ssucc
                    depth[succ] = d + 1
                    was_closed = closed[succ] == iteration
                    if was_closed.any():
                        incons.update(succ[was_closed].tolist())
                        keep = ~was_closed
                        succ, newg, hsucc = succ[keep], newg[keep], hsucc[keep]
                        ssucc = ssucc[keep] if ssucc is not None else None
                    keys = newg + eps * (hsucc + ssucc) if shaped and ssucc is not None else newg + eps * hsucc
                    for k, hv, sv in zip(keys.tolist(), hsucc.tolist(), succ.tolist()):
                        heapq.heappush(heap, (k, hv, sv))
            if self.on_progress is not None and now >= self.next_progress:
                self.next_progress = now + lim.progress_period
                self.on_progress(self._progress(eps, best_cost, now - self.t0))

    def _undefer(self, eps: float, shaped: bool, iteration: int) -> None:
        """The states deferred in this iteration (in INCONS, not closed) back onto OPEN, and no more deferring in
        it: OPEN ran dry before the goal was reached."""
        g1, hh, sh = self.g1, self.h, self.shape
        back = [t for t in self.incons if self.closed[t] != iteration]
        self.incons.difference_update(back)
        for t in back:
            g = g1[t] - 1.0
            heapq.heappush(self.heap, (float(g + eps * (hh[t] + (sh[t] if shaped else 0.0))), float(hh[t]), t))
        self.undeferred = True

    def _progress(self, eps: float, best: float, elapsed: float) -> dict:
        k = min(self.n_recent, self.RECENT)
        keys = self.recent[:k] if self.n_recent <= self.RECENT else np.roll(self.recent, -(self.n_recent % self.RECENT))
        recent = self.recent_pose(keys) if self.recent_pose is not None else np.zeros((0, 3))
        return {"expansions": self.expansions, "epsilon": eps, "best_cost": best if np.isfinite(best) else None,
                "elapsed": elapsed, "recent": recent}
