"""ARA*'s coarse deferral while epsilon > 1: one expansion per coarse cell, the rest wait in INCONS.

On a grid whose straight-line heuristic floods a cup (the flat cost-to-go a riser's pocket gives the search), the
inflated iterations expand fewer states; epsilon 1 still reaches the optimum; the measured bound of a first
solution still bounds it; and a passage only reachable through deferred states is still found.
"""
from __future__ import annotations

import numpy as np

from services.planner.search.ara_star import ARAStar, SearchLimits
from tests.planner.test_search import Grid


class CoarseGrid(Grid):
    """``Grid`` with steps of up to two cells each way, its states grouped in ``factor`` x ``factor`` blocks of
    cells for deferral (a block no wider than a step, as the step set's sampling is)."""

    reach = 2

    def __init__(self, factor: int, **kw):
        super().__init__(**kw)
        self.factor = factor

    def defer_factor(self) -> int:
        return self.factor

    def coarse_key(self, k: int, factor: int) -> int:
        if k == self.target:
            return -1
        x, y = self.xy(k)
        return (y // factor) * -(-self.w // factor) + x // factor


def thick(cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Walls two cells thick (a step of two cells cannot jump them)."""
    return sorted({(x + dx, y + dy) for x, y in cells for dx in (0, 1) for dy in (0, 1)})


def cup() -> list[tuple[int, int]]:
    """A U of walls opening towards the start at (0, 0), in front of the far corner's goal."""
    return thick([(22, y) for y in range(8, 30)] + [(x, 8) for x in range(10, 23)]
                 + [(x, 22) for x in range(10, 23)])


def search_grid(factor: int, walls, **limits):
    g = CoarseGrid(factor, w=30, h=30, walls=walls)
    return g, ARAStar(g, SearchLimits(max_time=30.0, **limits)).run(0, -1, g.hval(0))


def test_inflated_search_expands_fewer_states_and_epsilon_one_still_reaches_the_optimum():
    fine, first_fine = search_grid(1, cup(), initial_epsilon=3.0, first_solution_only=True)
    coarse, first_coarse = search_grid(2, cup(), initial_epsilon=3.0, first_solution_only=True)
    assert first_fine.path and first_coarse.path
    assert len(coarse.expanded) < 0.6 * len(fine.expanded)
    _, optimal = search_grid(1, cup(), initial_epsilon=1.0)
    _, anytime = search_grid(2, cup(), initial_epsilon=3.0, decrease_epsilon=1.0)
    assert optimal.status == anytime.status == "optimal" and anytime.epsilon == 1.0
    assert abs(anytime.cost - optimal.cost) < 1e-9
    # deferred states are open: the first solution's measured bound holds against the optimum
    assert first_coarse.cost <= first_coarse.epsilon * optimal.cost + 1e-9


def test_a_passage_reached_only_through_deferred_states_is_still_found():
    # a tunnel through a wall three cells thick (x 15..17, one 3 x 3 block): a step of two cells from its first
    # cell reaches its last, still in the block, so the way through is deferred until OPEN runs dry
    walls = [(x, y) for x in (15, 16, 17) for y in range(30) if y != 16]
    g = CoarseGrid(3, w=30, h=30, walls=walls)
    search = ARAStar(g, SearchLimits(max_time=30.0, initial_epsilon=3.0, first_solution_only=True))
    res = search.run(0, -1, g.hval(0))
    _, optimal = search_grid(1, walls, initial_epsilon=1.0)
    assert search.undeferred
    assert res.path is not None and res.path[-1] == g.size
    assert res.cost <= res.epsilon * optimal.cost + 1e-9
    assert np.isfinite(res.cost)
