"""ARA*: anytime repairing A* over dense integer state keys, with budgets, cancel and callbacks.

The environment owns the graph: ``expand(state, parent, depth)`` returns successor keys, edge costs and
their heuristic values as arrays. Keys index flat arrays (g, parent, h, depth, closed stamp) allocated
zeroed (lazily paged by the OS), so only touched states cost memory. The search tree is kept between
epsilon iterations; states improved while closed wait in INCONS, as in Likhachev et al. (2003).
"""
from __future__ import annotations

import heapq
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from services.planner.lazy_array import lazy_zeros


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
        heap: list[tuple[float, float, int]] = [(eps * (start_h + (start_shape if shaped else 0.0)), start_h, start)]
        incons: set[int] = set()
        iteration = 1
        status = "exhausted"
        first: float | None = None
        best_path, best_cost, best_eps, solutions = None, float("inf"), float("nan"), 0
        best_partial, best_partial_h = start, start_h
        next_progress = t0 + lim.progress_period
        eps_times: list[tuple[float, float]] = []
        g1, hh, closed, depth, parent, sh = self.g1, self.h, self.closed, self.depth, self.parent, self.shape
        goal = self.goal
        while True:
            while heap:
                g_goal = g1[goal] - 1.0 if g1[goal] > 0 else float("inf")
                if g_goal <= heap[0][0] + 1e-12:
                    break
                key, h_s, s = heapq.heappop(heap)
                if closed[s] == iteration:
                    continue
                gs = g1[s] - 1.0
                if key > gs + eps * (hh[s] + (sh[s] if shaped else 0.0)) + 1e-9:
                    continue
                closed[s] = iteration
                now = time.perf_counter()
                if now > deadline:
                    status = "timeout"
                    heapq.heappush(heap, (key, h_s, s))
                    closed[s] = 0
                    break
                if self.cancel is not None and self.cancel.is_set():
                    status = "cancelled"
                    break
                if lim.max_expansions and self.expansions >= lim.max_expansions:
                    status = "expansions"
                    break
                self.expansions += 1
                self.recent[self.n_recent % self.RECENT] = s
                self.n_recent += 1
                if h_s < best_partial_h and s != goal:
                    best_partial, best_partial_h = s, h_s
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
                if self.on_progress is not None and now >= next_progress:
                    next_progress = now + lim.progress_period
                    self.on_progress(self._progress(eps, best_cost, now - t0))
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
            states = np.fromiter((sv for _, _, sv in heap), np.int64, len(heap))
            states = np.unique(np.concatenate([states[closed[states] != iteration],
                                               np.fromiter(incons, np.int64, len(incons))]))
            open_f = (g1[states] - 1.0) + hh[states]
            # the measured bound: every cheaper path passes through OPEN or INCONS with an f below g(goal) (any
            # expansion order, any admissible heuristic, consistent or not); epsilon itself bounds nothing once a
            # shaping term or an inconsistent heuristic ordered the iteration
            if not len(states):
                bound = 1.0
            else:
                bound = g_goal / max(float(open_f.min()), 1e-12)
            proven = bound <= 1.0 + 1e-9
            best_eps = 1.0 if proven else float(bound)
            eps_times.append((best_eps, time.perf_counter() - t0, best_cost))
            if proven or lim.first_solution_only:
                status = "optimal" if proven else "first_solution"
                break
            eps = max(1.0, min(eps - lim.decrease_epsilon, bound))
            shaped = eps > 1.0
            iteration += 1
            incons = set()
            keys = open_f + (eps - 1.0) * hh[states] + (eps * sh[states] if shaped else 0.0)
            heap = list(zip(keys.tolist(), hh[states].tolist(), states.tolist()))
            heapq.heapify(heap)
            if time.perf_counter() > deadline:
                status = "timeout"
                break
        return SearchResult(path=best_path, cost=best_cost, epsilon=best_eps, status=status,
                            expansions=self.expansions, time_to_first_solution=first,
                            elapsed=time.perf_counter() - t0, solutions=solutions,
                            best_partial=self.path_to(best_partial) if best_path is None else None,
                            epsilon_times=eps_times, started_at=t0)

    def _progress(self, eps: float, best: float, elapsed: float) -> dict:
        k = min(self.n_recent, self.RECENT)
        keys = self.recent[:k] if self.n_recent <= self.RECENT else np.roll(self.recent, -(self.n_recent % self.RECENT))
        recent = self.recent_pose(keys) if self.recent_pose is not None else np.zeros((0, 3))
        return {"expansions": self.expansions, "epsilon": eps, "best_cost": best if np.isfinite(best) else None,
                "elapsed": elapsed, "recent": recent}
