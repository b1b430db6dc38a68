"""The time budget covers the whole request: a budget used up before the search starts leaves the search none."""
from __future__ import annotations

import time

import numpy as np

from common.model.errors import ErrorCode
from common.model.messages import Pose, StepPlanRequest
from services.planner.core.lazy_array import lazy_zeros
from services.planner.planner import Planner
from services.planner.search.ara_star import ARAStar, SearchLimits
from tests.planner.test_search import Grid


def test_no_time_left_stops_the_search_at_once():
    for limits in (SearchLimits(max_time=0.0), SearchLimits(max_time=10.0, deadline=time.perf_counter() - 1.0)):
        g = Grid()
        res = ARAStar(g, limits).run(0, -1, g.hval(0))
        assert res.status == "timeout" and res.expansions == 0 and res.path is None


def test_a_budget_smaller_than_the_preparation_is_a_timeout(params, flat_map, start_feet):
    """Preparing a request (placing the goal, the heuristic's tables) takes far more than 0.1 ms: the answer is
    TIMEOUT once the budget is gone, not an unbounded search (the expansion cap only ends a regression)."""
    p = Planner()
    p.load(params["default"].merged({"informed_heuristic": {"scale": 0.3}}))
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start_feet, max_planning_time=1e-4,
                          max_expansions=3000)
    res = p.plan(req, flat_map)
    assert res.status == ErrorCode.TIMEOUT, (res.status, res.stats.get("search_status"))
    assert res.stats["expansions"] == 0 and res.stats["planning_time"] > 0 and res.plan is None
    assert "ran out while preparing" in res.message


def test_lazy_zeros_are_zero_and_writable():
    a = lazy_zeros((3_000_000, 2), np.float32)
    assert a.shape == (3_000_000, 2) and a.dtype == np.float32 and not a.any()
    a[[5, 2_999_999], 1] = 7.0
    assert a.sum() == 14.0
    assert lazy_zeros(10, bool).shape == (10,)
