"""The perturbed benchmark's judging, without services: landed feet against the simulator's ground truth (a late
box that had appeared, a stair edge, a riser too high), and the counts a case sums up."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks.walk_judge import Appearance, Landing, Limits, judge_walk, on_boxes, overlaps, settle
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world, rectangle

ROOT = Path(__file__).resolve().parents[2]

LIMITS = Limits.from_params(parameter_sets()["default"])


def _foot(x: float, y: float, z: float = 0.0, yaw: float = 0.0, leg: str = "left") -> dict:
    return {"leg": leg, "pose": {"position": [x, y, z], "orientation": [0.0, 0.0, math.sin(yaw / 2),
                                                                          math.cos(yaw / 2)]}}


def test_a_landing_reads_its_pose_from_the_foot_form():
    land = Landing.from_foot(_foot(1.0, 0.2, 0.05, yaw=0.5, leg="right"), number=3)
    assert (land.foot.leg, land.number) == ("right", 3)
    assert list(land.foot.pose.position) == pytest.approx([1.0, 0.2, 0.05])
    assert list(land.foot.pose.rpy) == pytest.approx([0.0, 0.0, 0.5], abs=1e-12)


def test_a_foot_flat_on_the_ground_is_valid_and_one_over_a_stair_edge_is_not():
    flat = settle(make_world("flat"), Landing.at("left", 1.0, 0.11, 0.0, 0.3), LIMITS)
    assert flat.faults == [] and flat.support == 1.0 and flat.settled_z == pytest.approx(0.0)
    stairs = make_world("stairs")  # the first riser (0.15 m) at x 0.6
    half = settle(stairs, Landing.at("left", 0.6, 0.11, 0.15, 0.0), LIMITS)
    assert any(f.startswith("support") for f in half.faults), half
    tread = settle(stairs, Landing.at("left", 0.75, 0.11, 0.15, 0.0), LIMITS)
    assert tread.faults == [], tread
    low = settle(stairs, Landing.at("left", 0.75, 0.11, 0.0, 0.0), LIMITS)  # planned at ground level, a tread under it
    assert low.faults and "into the sole" in low.faults[0] and low.settled_z == pytest.approx(0.15)


def test_rectangles_overlap_only_with_area():
    a = rectangle(0.0, 0.0, 0.26, 0.14, 0.0)
    assert overlaps(a, rectangle(0.25, 0.0, 0.26, 0.14, 0.0))
    assert not overlaps(a, rectangle(0.27, 0.0, 0.26, 0.14, 0.0))
    assert overlaps(a, rectangle(0.16, 0.10, 0.1, 0.1, np.pi / 4))      # a turned corner reaches in
    assert not overlaps(a, rectangle(0.18, 0.12, 0.1, 0.1, np.pi / 4))  # beside the corner: only the boxes round them meet


def test_a_walk_over_a_late_box_counts_the_landings_after_it_appeared():
    world = make_world("flat_late_box")
    box = world.late[0]
    cx, cy, cz = box.center(seed=1)
    appeared = [Appearance((cx, cy, cz), box.size, box.yaw, after_landings=2)]
    landings = [Landing.at("left", cx, cy + 0.11, 0.0, 0.0, number=2),        # before the box: fine
                Landing.at("right", cx - 0.6, cy - 0.11, 0.0, 0.0, number=3),  # clear of it
                Landing.at("left", cx, cy + 0.11, 0.0, 0.0, number=4),         # on it
                Landing.at("right", cx + 0.2, cy - 0.11, 0.0, 0.0, number=5)]  # its heel over the box's far edge
    res = judge_walk(world, landings, appeared, LIMITS)
    assert (res["landings"], res["on_obstacle"], res["invalid"]) == (4, 2, 2), res["faults"]
    assert res["faults"][0].startswith("landing 4") and "on the late box" in res["faults"][0]
    assert on_boxes(landings[2], appeared, LIMITS.foot) and not on_boxes(landings[1], appeared, LIMITS.foot)


def test_a_riser_between_the_feet_higher_than_the_robot_steps_is_counted():
    stairs = make_world("stairs")
    ok = judge_walk(stairs, [Landing.at("left", 0.3, 0.11, 0.0, 0.0, number=1),
                             Landing.at("right", 0.75, -0.11, 0.15, 0.0, number=2)], [], LIMITS)
    assert ok["invalid"] == 0, ok["faults"]
    tall = judge_walk(stairs, [Landing.at("left", 0.3, 0.11, 0.0, 0.0, number=1),
                               Landing.at("right", 1.05, -0.11, 0.30, 0.0, number=2)], [], LIMITS)
    assert tall["invalid"] == 1 and "other foot" in tall["faults"][0]


def _feet(lx: float, rx: float, ly: float = 0.11, ry: float = -0.11) -> dict:
    return {"left": _foot(lx, ly), "right": _foot(rx, ry, leg="right")}


def test_the_benchmark_counts_landings_holds_and_sums_a_case():
    from benchmarks.live_walk_perturbed import (
        appearances,
        held_max,
        landing_errors,
        landings_from_feet,
        longest_hold,
        summarise,
    )
    stream = [(0.0, _feet(0.0, 0.0)), (0.1, _feet(0.0, 0.0)), (0.4, _feet(0.3, 0.0)), (0.5, _feet(0.3, 0.0)),
              (0.8, _feet(0.3, 0.6))]
    lands = landings_from_feet(stream)
    assert [(x.foot.leg, x.number, x.foot.pose.x, x.t) for x in lands] == [("left", 1, 0.3, 0.4), ("right", 2, 0.6, 0.8)]
    fb = [(0.0, {"state": "ACTIVE"}), (1.0, {"state": "PAUSED"}), (1.4, {"state": "ACTIVE", "hold": True}),
          (2.5, {"state": "ACTIVE"}), (3.0, {"state": "PAUSED"})]
    assert held_max(fb) == pytest.approx(1.5) and held_max(fb, end=5.0) == pytest.approx(2.0)
    held = [(0.0, {"state": "ACTIVE", "last_performed": 3}),
            (1.0, {"state": "ACTIVE", "last_performed": 3, "hold": {"kind": "landing", "reason": "not reachable"}}),
            (1.5, {"state": "ACTIVE", "last_performed": 3, "hold": {"kind": "map_check", "reason": "waits"}}),
            (2.2, {"state": "ACTIVE", "last_performed": 4}), (3.0, {"state": "PAUSED", "message": "paused"}),
            (3.5, {"state": "ACTIVE"})]
    assert longest_hold(held) == "1.20 s after step 3: landing>map_check (not reachable)"
    assert longest_hold(fb[:1]) == ""
    example = json.loads((ROOT / "schemas" / "step_control_feedback.json").read_text())["examples"][0]
    (landing,) = example["landings"]
    want = math.hypot(*(a - b for a, b in zip(landing["planned"]["position"][:2], landing["actual"]["position"][:2])))
    assert landing_errors([(0.0, example), (0.1, example)]) == [pytest.approx(want)]
    unreported = dict(example, landings=[dict(landing, reported=False)])
    assert landing_errors([(0.0, unreported)]) == [] and landing_errors([(0.0, {"steps": [{"index": 1}]})]) == []
    log = ('sim-sensor: flat_late_box at 5.0 Hz\nsim-sensor: appeared {"name": "late_box", "center": [1.45, 0.01, '
           '0.175], "size": [0.3, 0.5, 0.35], "yaw": 0.0, "steps": 2, "elapsed_s": 3.0}\n')
    (box,) = appearances(log)
    assert box.after_landings == 2 and box.center == (1.45, 0.01, 0.175)
    row = summarise([{"reached": True, "goal_error_m": 0.02, "invalid": 1, "on_obstacle": 1, "held_s": 0.4,
                      "replans": 2, "stitched": 1, "refused": 0, "give_up_s": None, "landings": 9, "applied": True},
                     {"reached": False, "goal_error_m": 0.9, "invalid": 0, "on_obstacle": 2, "held_s": 1.2,
                      "replans": 1, "stitched": 1, "refused": 1, "give_up_s": 0.3, "unreachable": "ENCLOSED",
                      "landings": 5, "applied": True, "landing_errors": [0.01, 0.03]}])
    assert row["runs"] == 2 and row["reached"] == 1 and row["goal_error_m"]["max"] == 0.9
    assert (row["invalid_steps_executed"], row["steps_on_obstacle"], row["refused"]) == (1, 3, 1)
    assert row["held_s"]["max"] == 1.2 and row["give_up_s"] == 0.3 and row["unreachable"] == ["ENCLOSED"]
    assert row["landing_error_m"]["max"] == 0.03 and row["perturbation_applied"]


def test_a_plan_on_the_ground_truth_map_passes_the_judge():
    """The judge and the planner agree on the truth: every step of a plan made on the stairs' exact map is valid
    (so a fault counted in a walk comes from where the feet went, not from the judge)."""
    from common.model.messages import Feet, Pose, StepPlanRequest
    from common.pluginlib.config import parameter_sets
    from common.sim.worlds import rasterize
    from services.planner.planner import Planner
    params = parameter_sets()["default"]
    planner = Planner()
    planner.load(params)
    world = make_world("stairs")
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(*world.goal[:2], 0.0), start=Feet.from_pose(Pose(), 0.22),
                                       max_planning_time=5.0, first_solution_only=True),
                       rasterize(world, 0.02, (-1.0, 5.0), (-2.0, 2.0)))
    assert res.ok, res.message
    landings = [Landing.from_foot(s.foot.to_dict(), i + 1) for i, s in enumerate(res.plan.steps)]
    out = judge_walk(world, landings, [], Limits.from_params(params))
    assert out["landings"] >= 8 and out["invalid"] == 0, out["faults"]
