"""CDR against bytes ROS 2 itself wrote (rclpy's serialize_message, Jazzy; scripts/ros2_rclpy_golden.py): the
gateway reads RViz's goal and a driver's cloud from them, and writes its Path, MarkerArray and walk state for the
same plan byte for byte as ROS does, except for alignment padding: Fast-CDR leaves whatever was in its buffer
there, rosbags writes zeros, and readers skip it."""
import json
from pathlib import Path

import numpy as np
import pytest

from common.model.codec import unpack_array
from services.ros2 import types
from services.ros2.gateway import GatewayConfig, Translator

GOLDEN = json.loads((Path(__file__).parent / "golden_cdr.json").read_text())
STAMP_NS = GOLDEN["stamp"][0] * 1_000_000_000 + GOLDEN["stamp"][1]


def golden(name: str) -> bytes:
    return bytes.fromhex(GOLDEN["cases"][name]["cdr"])


def assert_same_cdr(ours: bytes, ros: bytes) -> None:
    """Equal bytes, but for runs that we write as zeros, shorter than 8 bytes, that end on an 4- or 8-byte
    boundary of the CDR body (after the 4-byte header): alignment padding."""
    assert len(ours) == len(ros)
    i = 0
    while i < len(ours):
        if ours[i] == ros[i]:
            i += 1
            continue
        j = i
        while j < len(ours) and ours[j] != ros[j]:
            assert ours[j] == 0, f"byte {j} differs and is not padding: {ours[j]:#x} vs {ros[j]:#x}"
            j += 1
        while j < len(ours) and ours[j] == 0 and (j - 4) % 4:  # padding may also hold zeros by chance
            j += 1
        assert j - i < 8 and (j - 4) % 4 == 0, f"bytes {i}..{j} differ and are not alignment padding"
        i = j


@pytest.fixture(scope="module")
def tr():
    return Translator(GatewayConfig())


def plan() -> dict:
    steps = []
    for index, leg, x, y, z, qz, qw, risk, valid in GOLDEN["plan"]:
        steps.append({"index": index, "foot": {"leg": leg, "pose": {"position": [x, y, z],
                                                                    "orientation": [0.0, 0.0, qz, qw]}},
                      "risk": risk, "valid": valid})
    return {"steps": steps}


@pytest.mark.parametrize("name", sorted(GOLDEN["cases"]))
def test_rosbags_reads_and_rewrites_ros_bytes_exactly(tr, name):
    case = GOLDEN["cases"][name]
    raw = golden(name)
    assert raw[:4] == b"\x00\x01\x00\x00"
    assert_same_cdr(tr.encode(tr.decode(raw, case["type"]), case["type"]), raw)


def test_rviz_goal_becomes_a_plan_request(tr):
    req = tr.goal_to_request(tr.decode(golden("goal"), types.POSE))
    assert req.goal.position.tolist() == [1.5, -0.25, 0.0]
    assert abs(req.goal.yaw - np.pi / 4) < 1e-6
    assert req.start is None and req.max_planning_time == 2.0


def test_driver_cloud_becomes_terrain_points(tr):
    msg = tr.decode(golden("cloud"), types.POINTS)
    out = tr.cloud_to_points(msg, np.array([0.0, 0.0, 1.6]))
    pts = unpack_array(out["points"])
    assert pts.dtype == np.float32 and pts.shape == (3, 3)
    assert np.allclose(pts, [[0.5, 0.0, 0.01], [1.0, 0.25, -0.02], [2.0, -1.0, 0.3]])
    assert out["origin"] == [0.0, 0.0, 1.6] and out["frame"] == "world"
    assert out["stamp"] == pytest.approx(GOLDEN["stamp"][0] + GOLDEN["stamp"][1] * 1e-9)


def test_path_and_markers_are_the_bytes_ros_writes(tr):
    assert_same_cdr(tr.encode(tr.plan_to_path(plan(), STAMP_NS), types.PATH), golden("path"))
    assert_same_cdr(tr.encode(tr.plan_to_markers(plan(), STAMP_NS), types.MARKERS), golden("markers"))


def test_walk_state_is_the_json_string_ros_reads(tr):
    fb = {"state": "ACTIVE", "walk_id": 1, "plan_id": "p1", "last_performed": 2, "currently_executing": 3,
          "first_changeable": 4, "queue_size": 2, "stopped": False, "error_code": None, "message": "",
          "seq": 17, "steps": []}
    assert_same_cdr(tr.encode(tr.walk_state(fb), types.STRING), golden("walk_state"))
