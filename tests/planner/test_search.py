"""ARA* on a small grid graph whose optimum is known."""
from __future__ import annotations

import threading

import numpy as np

from services.planner.search.ara_star import ARAStar, SearchLimits


class Grid:
    """An 8-connected W x H grid with walls; the goal key is ``size`` (reached from cell ``target``). A step moves
    up to ``reach`` cells each way."""

    reach = 1

    def __init__(self, w=30, h=30, walls=(), target=None):
        self.w, self.h = w, h
        self.size = w * h
        self.walls = set(walls)
        self.target = target if target is not None else self.size - 1
        self.expanded = []

    def xy(self, k):
        return k % self.w, k // self.w

    def hval(self, k):
        x, y = self.xy(k)
        tx, ty = self.xy(self.target)
        return float(np.hypot(x - tx, y - ty))

    def expand(self, s, parent, depth):
        self.expanded.append(s)
        if s == self.size:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        if s == self.target:
            return np.array([self.size]), np.array([0.0]), np.array([0.0])
        x, y = self.xy(s)
        keys, costs = [], []
        for dx in range(-self.reach, self.reach + 1):
            for dy in range(-self.reach, self.reach + 1):
                nx, ny = x + dx, y + dy
                if (dx or dy) and 0 <= nx < self.w and 0 <= ny < self.h and (nx, ny) not in self.walls:
                    keys.append(ny * self.w + nx)
                    costs.append(float(np.hypot(dx, dy)))
        k = np.array(keys, np.int64)
        return k, np.array(costs), np.array([self.hval(int(v)) for v in k])


def wall():
    return [(15, y) for y in range(0, 28)]


def test_reaches_the_optimum_at_epsilon_one_and_improves_monotonically():
    g = Grid(walls=wall())
    sols = []
    res = ARAStar(g, SearchLimits(max_time=10.0, initial_epsilon=5.0, decrease_epsilon=1.0),
                  on_solution=lambda p, c, e: sols.append((c, e))).run(0, -1, g.hval(0))
    assert res.status == "optimal" and res.epsilon == 1.0
    optimal = ARAStar(Grid(walls=wall()), SearchLimits(initial_epsilon=1.0)).run(0, -1, g.hval(0))
    assert abs(res.cost - optimal.cost) < 1e-9
    assert [c for c, _ in sols] == sorted(c for c, _ in sols)[::-1]
    assert res.path[0] == 0 and res.path[-1] == g.size
    assert res.time_to_first_solution <= res.elapsed


def test_reuses_the_tree_between_epsilons():
    g1 = Grid(walls=wall())
    ARAStar(g1, SearchLimits(initial_epsilon=3.0, decrease_epsilon=1.0)).run(0, -1, g1.hval(0))
    fresh = 0
    for eps in (3.0, 2.0, 1.0):
        g = Grid(walls=wall())
        ARAStar(g, SearchLimits(initial_epsilon=eps, first_solution_only=True)).run(0, -1, g.hval(0))
        fresh += len(g.expanded)
    assert len(g1.expanded) < fresh


def test_budgets_cancel_and_exhaustion():
    g = Grid(walls=wall())
    res = ARAStar(g, SearchLimits(max_expansions=5)).run(0, -1, g.hval(0))
    assert res.status == "expansions" and res.expansions == 5 and res.path is None
    assert res.best_partial[0] == 0
    cancel = threading.Event()
    cancel.set()
    assert ARAStar(Grid(), SearchLimits(), cancel=cancel).run(0, -1, 1.0).status == "cancelled"
    closed = Grid(walls=[(15, y) for y in range(30)])
    res = ARAStar(closed, SearchLimits(initial_epsilon=1.0)).run(0, -1, closed.hval(0))
    assert res.status == "exhausted" and res.path is None
    deep = Grid()
    res = ARAStar(deep, SearchLimits(max_depth=5)).run(0, -1, deep.hval(0))
    assert res.path is None


def test_progress_reports_recent_expansions_bounded():
    g = Grid(60, 60, walls=[(30, y) for y in range(58)])
    seen = []
    ARAStar(g, SearchLimits(initial_epsilon=1.0, progress_period=0.0), on_progress=seen.append,
            recent_pose=lambda keys: np.column_stack([keys % 60, keys // 60, np.zeros(len(keys))])).run(
        0, -1, g.hval(0))
    assert seen and all(len(p["recent"]) <= ARAStar.RECENT for p in seen)
    assert seen[-1]["expansions"] > ARAStar.RECENT


def test_deterministic():
    a, b = Grid(walls=wall()), Grid(walls=wall())
    ra = ARAStar(a, SearchLimits(initial_epsilon=4.0)).run(0, -1, a.hval(0))
    rb = ARAStar(b, SearchLimits(initial_epsilon=4.0)).run(0, -1, b.hval(0))
    assert ra.path == rb.path and a.expanded == b.expanded
