"""A robot defined only in YAML, as the integrator guide adds one, plans as directly as the default robot.

Issue 31: robots with short steps and a pitch limit under the 15 deg ramp spent hundreds of expansions per replan
at its foot (the guide pulled their feet to face straight up it), the default robot one per step. The figure
compared is expansions per step of the plan, against the default set's on the same map in the same run, so the
test is about the search, not the machine's load (before the guide knew slopes: 2.6 and 1.8 against 1.0).
"""
from __future__ import annotations

import statistics
import textwrap

import pytest

from benchmarks.shipped_sets import replans_along
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from services.planner.planner import Planner

# a robot of its integrator's own: the default set's planner and lattice, thormang3's feet, steps and limits
WALKER = textwrap.dedent("""\
    parameter_sets:
      yaml_walker:
        inherit: default
        robot: yaml_walker
        foot:
          size: {x: 0.22, y: 0.15, z: 0.015}
          separation: 0.217
        upper_body:
          size: {x: 0.7, y: 1.1, z: 1.5}
          origin_shift: {x: -0.1, y: 0.0}
          min_height: 0.5
        step_range:
          x: [0.0, -0.10, -0.08, -0.05, 0.05, 0.10, 0.13]
          y: [0.18, 0.18, 0.25, 0.30, 0.30, 0.25, 0.18]
          yaw: [-0.05, 0.30]
          sampling: 0.02
        max_step_height: 0.20
        max_roll: 0.25
        max_pitch: 0.25
        step: {swing_height: 0.10, max_swing_height: 0.25, duration: 1.0}
    """)


def _expansions_per_step(planner: Planner, params, world, terrain) -> tuple[float, float]:
    """(first plan, median replan along it) expansions per step of the plan found, first solutions on ``terrain``."""
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params.get_float("foot/separation"))
    gx, gy, gyaw = world.goal
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start, max_planning_time=5.0,
                          first_solution_only=True)
    res = planner.plan(req, terrain)
    assert res.ok, res.message
    first = res.stats["expansions"] / len(res.plan.steps)
    replans = replans_along(planner, res.plan, req, terrain, 1.0)
    assert replans and all(r["ok"] for r in replans), replans
    return first, statistics.median(r["expansions"] / r["steps"] for r in replans)


@pytest.mark.parametrize("scenario", ["pitch_ramp"])
def test_a_yaml_only_robot_plans_in_as_few_expansions_per_step_as_the_default(scenario, tmp_path, monkeypatch,
                                                                              scanned_maps):
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "yaml_walker.yaml").write_text(WALKER)
    monkeypatch.setenv("FOOTSTEP_CONFIG", str(tmp_path))
    sets = parameter_sets()
    world, terrain = scanned_maps(scenario)
    figures = {}
    for name in ("default", "yaml_walker"):
        p = Planner()
        p.load(sets[name])
        figures[name] = _expansions_per_step(p, sets[name], world, terrain)
    (d_first, d_replan), (k_first, k_replan) = figures["default"], figures["yaml_walker"]
    assert k_first <= 2.0 * max(d_first, 1.0), figures
    assert k_replan <= 2.0 * max(d_replan, 1.0), figures
