"""Bad (and a few good) payloads per key, shared by the fuzz, memory and load tests."""
from __future__ import annotations

import copy
import json
from collections.abc import Iterator

import msgpack

from common.model.messages import Feet, Pose, StepPlanRequest

JSON = "application/json"
MSGPACK = "application/msgpack"


def start_feet() -> dict:
    return Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22).to_dict()


def plan_request(goal=(1.0, 0.0), time_budget=0.3, **kw) -> dict:
    return StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], 0.0), start=Feet.from_dict(start_feet()),
                           mode="2d", max_planning_time=time_budget, first_solution_only=True, **kw).to_dict()


def small_plan() -> dict:
    """A hand-made three-step plan (no planner needed)."""
    start = start_feet()
    steps = []
    for i, (leg, x, y) in enumerate([("right", 0.25, -0.11), ("left", 0.5, 0.11), ("right", 0.5, -0.11)]):
        steps.append({"index": i, "foot": {"leg": leg, "pose": {"position": [x, y, 0.0],
                                                                 "orientation": [0.0, 0.0, 0.0, 1.0]}},
                      "swing_height": 0.1, "step_duration": 0.63})
    return {"id": "p", "start": start, "goal": start, "steps": steps}


def with_position(plan: dict, value: list) -> dict:
    out = copy.deepcopy(plan)
    out["steps"][0]["foot"]["pose"]["position"] = value
    return out


def generic_bad() -> Iterator[tuple[bytes, str]]:
    """Payloads no key accepts: malformed, deep, wrong types, huge numbers."""
    yield b"[" * 50000, JSON
    yield b"\x91" * 50000, MSGPACK
    yield b"{" * 10 + b"}", JSON
    yield b"\xc1\xff\x00", MSGPACK
    yield b"not json at all", JSON
    yield json.dumps([1, 2, 3]).encode(), JSON
    yield json.dumps({"a": [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]}).encode(), JSON
    yield msgpack.packb({"x": 2 ** 64 - 1}), MSGPACK
    yield b'{"x": 1e999}', JSON
    yield b'{"x": NaN}', JSON
    yield json.dumps({"id": "x" * 100000}).encode(), JSON
    yield msgpack.packb([None] * 1000), MSGPACK
    yield msgpack.packb({"k": b"\x00" * 200000}), MSGPACK


def key_specific_bad() -> dict[str, list[dict]]:
    """Requests that decode fine but are wrong for one key (the issue's findings among them)."""
    plan = small_plan()
    no_start = copy.deepcopy(plan)
    del no_start["start"]
    far = copy.deepcopy(plan_request())
    far["start"]["left"]["pose"]["position"] = [0, -1e307, 0]
    return {
        "planner/plan": [far, {"goal": {"position": [1e300, 0, 0]}}, {"goal": {"position": [1, 0]}},
                         {**plan_request(), "max_steps": 2 ** 62}, {**plan_request(), "max_planning_time": -1},
                         {**plan_request(), "parameter_set": "nope"}, {"goal": "north"}],
        "planner/update_plan": [{"plan": with_position(plan, [0, 1e308, 0])}, {"plan": no_start},
                                {"plan": {"steps": [{}]}}, {"plan": plan, "modes": ["bogus"]}],
        "planner/edit_step": [{"plan": no_start, "index": 0, "pose": plan["steps"][0]["foot"]["pose"]},
                              {"plan": plan, "index": 99, "pose": plan["steps"][0]["foot"]["pose"]},
                              {"plan": plan, "index": 2 ** 62, "pose": {"position": [0, 0, 0]}},
                              {"plan": plan, "index": -1, "pose": {"position": [0, 0, 0]}}],
        "planner/stitch": [{"plan": plan, "new_plan": plan, "pivot": 2 ** 62}, {"plan": no_start, "new_plan": plan},
                           {"plan": plan, "new_plan": {"steps": []}, "pivot": 7}],
        "planner/replan": [{"plan": plan, "from_index": 99}, {"plan": no_start, "from_index": 1},
                           {"plan": plan, "to_index": 2 ** 62}, {"plan": plan, "goal": {"position": [1e300, 0, 0]}}],
        "planner/cancel": [{"id": "nobody"}, {"id": 7}, {}],
        "terrain/query": [{"positions": [[1e300, 0]]}, {"positions": [[0, 0, 0, 0]]}, {"positions": []},
                          {"positions": {"dtype": "float64", "shape": [1, 2], "data": b"\x00" * 3}},
                          {"positions": {"dtype": "float64", "shape": [1, 2],
                                         "data": b"\x00\x00\x00\x00\x00\x00\xf0\x7f" * 2}},
                          {"positions": {"dtype": "float64", "shape": [1, 2],
                                         "data": b"\xff\xff\xff\xff\xff\xff\xef\x7f" * 2}},
                          {"positions": [[0, 0]], "fields": ["support"], "yaw": 1e300},
                          {"positions": [[0, 0]], "fields": ["support"], "foot_size": [0, 0]}],
        "terrain/map": [{"since_version": -1}, {"since_version": 2 ** 62, "map_id": "x"}, {"map_id": 7}],
        "terrain/save": [{"path": 7}, {"path": ""}, {"bogus": 1}],
        "terrain/load": [{"path": "/nonexistent/footstep-fuzz.npz"}, {"name": "../x"}],
        "params/update": [{"name": "default", "params": {"step": {"swing_height": "abc"}}},
                          {"name": "default", "params": {"max_planning_time": -5}},
                          {"name": "../../etc", "params": {}}, {"name": "default", "params": {}, "revision": -3}],
        "params/activate": [{"role": "pilot", "name": "default"}, {"role": "planner", "name": "nope"}],
        "step_control/execute": [{"plan": no_start}, {"plan": with_position(plan, [1e308, 0, 0])},
                                 {"plan": plan, "mode": "sideways"}, {"plan": {"steps": []}}],
        "step_control/command": [{"command": "jump"}, {"command": 7}, {}],
    }


def big_bad() -> list[tuple[str, bytes, str]]:
    """Large payloads under each key's size limit that decode and then fail validation (allocator stress)."""
    plan = small_plan()
    steps = [copy.deepcopy(plan["steps"][0]) for _ in range(1500)]
    steps[-1]["index"] = -1
    big_plan = {"plan": {**plan, "steps": steps}}
    return [("planner/plan", json.dumps({"goal": [0.5] * 90000}).encode(), JSON),
            ("planner/update_plan", msgpack.packb(big_plan), MSGPACK),
            ("planner/edit_step", json.dumps({**big_plan, "index": 0, "pose": {"position": [0, 0, 0]}}).encode(), JSON)]
