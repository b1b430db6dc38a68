"""The shipped-sets benchmark says where each replan's time goes (issue 31's profile table), from the plan's stats."""
from __future__ import annotations

from benchmarks.shipped_sets import profile_table, replans_along
from benchmarks.stats import p50
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from services.planner.planner import Planner


def test_each_replan_reports_its_search_preparation_and_placements_and_the_table_gives_their_medians(flat_map):
    params = parameter_sets()["default"]
    planner = Planner()
    planner.load(params)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params.get_float("foot/separation"))
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(4.0, 0.0, 0.0), start=start, max_planning_time=5.0,
                          first_solution_only=True)
    res = planner.plan(req, flat_map)
    assert res.ok, res.message
    rows = replans_along(planner, res.plan, req, flat_map, 0.5)
    assert len(rows) >= 2 and all(r["ok"] for r in rows), rows
    for r in rows:
        assert 0.0 < r["search_ms"] < r["ms"] and 0.0 < r["prep_ms"] < r["ms"], r
        assert 0.0 < r["heuristic_prep_ms"] <= r["prep_ms"], r
        assert r["successors"] >= r["expansions"] > 0, r
        assert r["reused"] > 0, r  # the same planner placed these cells for the first plan
    table = profile_table({"default": {"flat": {"ok": True, "replans": rows}}}).splitlines()
    assert len(table) == 3 and table[2].startswith("| default | flat | ")
    cells = [c.strip() for c in table[2].strip("|").split("|")]
    assert cells[2] == format(p50([r["expansions"] for r in rows]), ".0f")
    assert cells[3] == format(p50([r["search_ms"] / r["expansions"] for r in rows]), ".3f")
    assert all(c != "-" for c in cells[2:]), table
