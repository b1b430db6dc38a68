"""The long-walk benchmark's figures, without services: the JSON line's exact form, which run's memory it
reports, the feet judged on long_trail's ground truth, and the memory read from /proc."""
from __future__ import annotations

import argparse
import math
import os

import pytest

from benchmarks.long_walk import TrailObserver, judge, parse_via, path_length, rss_mb, summarise, walk_command
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world

KEYS = ["runs", "reached", "goal_error_m", "distance_m", "duration_s", "walks", "waits_s", "replan_ms",
        "body_path_ms", "terrain_rss_mb", "planner_rss_mb"]


def _feet(x: float, y: float, z: float = 0.0, yaw: float = 0.0, half: float = 0.11) -> dict:
    q = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
    side = (-math.sin(yaw) * half, math.cos(yaw) * half)
    return {leg: {"leg": leg, "pose": {"position": [x + s * side[0], y + s * side[1], z], "orientation": q}}
            for leg, s in (("left", 1.0), ("right", -1.0))}


def _run(**kw) -> dict:
    base = {"reached": False, "goal_error_m": 1.0, "distance_m": 10.0, "duration_s": 20.0, "walks": 1,
            "wait_total_s": 0.5, "wait_max_s": 0.3, "replan_ms": [10.0, 20.0], "body_path_ms": [],
            "terrain_rss_mb": {"start": 300.0, "end": 310.0}, "planner_rss_mb": {"start": 500.0, "end": 505.0}}
    return {**base, **kw}


def test_the_json_line_has_exactly_the_issue_s_fields_and_no_body_path_without_samples():
    total = summarise([_run(reached=True, goal_error_m=0.02), _run(goal_error_m=3.0, walks=2, wait_max_s=1.5,
                                                                    terrain_rss_mb={"start": 290.0, "end": 350.0})])
    assert list(total) == KEYS
    assert list(total["waits_s"]) == ["total", "max"] and list(total["terrain_rss_mb"]) == ["start", "end"]
    assert (total["runs"], total["reached"], total["goal_error_m"], total["walks"]) == (2, 1, 3.0, 3)
    assert total["waits_s"] == {"total": 1.0, "max": 1.5}
    assert total["terrain_rss_mb"] == {"start": 290.0, "end": 350.0}  # the run that grew most
    assert total["replan_ms"] == {"median": 15.0, "p95": 20.0}  # over both runs' samples
    assert total["body_path_ms"] == {"median": None, "p95": None}
    assert summarise([_run(body_path_ms=[4.0, 6.0])])["body_path_ms"] == {"median": 5.0, "p95": 5.9}
    assert summarise([])["goal_error_m"] is None


def test_the_goal_error_comes_from_the_reported_feet_and_landings_are_judged_on_the_trail():
    world = make_world("long_trail")
    obs = TrailObserver("tcp/127.0.0.1:1")  # never started: no session, only its buffers
    walk = [_feet(0.0, 0.0), _feet(5.5, 0.0), _feet(9.0, 0.0), _feet(10.0, 3.0, 0.0, math.pi / 2)]
    obs.feet = [(float(t), f) for t, f in enumerate(walk)]
    obs.body_path_ms = [7.0]
    nav = {"duration_s": 12.0, "walks": 1, "wait_s": 0.0, "max_wait_s": 0.0, "replan_ms": [11.0],
           "body_path_ms": [99.0], "state": "FAILED", "message": "m"}
    out = judge(world, nav, obs, parameter_sets()["default"])
    assert out["goal_error_m"] == pytest.approx(math.hypot(30.0 - 10.0, 4.0 - 3.0))
    assert not out["reached"] and out["body_path_ms"] == [7.0]  # the planner's own figure first
    assert out["distance_m"] == pytest.approx(path_length([(0, 0), (5.5, 0), (9, 0), (10, 3)]))
    assert (out["landings"], out["invalid"]) == (6, 0), out["faults"]
    obs.feet.append((9.0, _feet(20.6, 4.5, 0.0, -math.pi / 2)))  # beside the stepping stones, over the pit
    again = judge(world, {}, obs, parameter_sets()["default"])
    assert again["invalid"] >= 1 and "other foot" in " ".join(again["faults"]), again["faults"]
    obs.feet[-1] = (9.0, _feet(20.5, 3.0, 0.0, -math.pi / 2))  # past the pit, on the floor
    assert judge(world, {}, obs, parameter_sets()["default"])["invalid"] == 0
    obs.body_path_ms = []
    assert judge(world, nav, obs, parameter_sets()["default"])["body_path_ms"] == [99.0]
    obs.feet = []
    assert judge(world, nav, obs, parameter_sets()["default"])["goal_error_m"] is None


def test_memory_is_read_from_proc_and_a_gone_process_has_none():
    mine = rss_mb(os.getpid())
    assert mine is not None and mine > 10.0
    assert rss_mb(None) is None and rss_mb(2 ** 22 + 12345) is None


def test_waypoints_are_checked_and_passed_to_walk_in_order():
    assert parse_via("20,2") == "20,2" and parse_via("1,2,0.5") == "1,2,0.5"
    for bad in ("20", "1,2,3,4", "a,b"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_via(bad)
    cmd = walk_command("tcp/127.0.0.1:9", (30.0, 4.0, 1.5), ["20,2", "25,0"])
    assert cmd[cmd.index("--via") + 1] == "20,2" and cmd[cmd.index("--via", cmd.index("--via") + 1) + 1] == "25,0"
    assert cmd[cmd.index("--goal") + 1:cmd.index("--goal") + 4] == ["30.000000", "4.000000", "1.500000"]
