import json
import math

import numpy as np
import pytest

from common.model import codec
from common.model import geometry as geo
from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, Step, StepPlan, StepPlanRequest, StepPlanResult


def test_arrays_round_trip_in_both_formats_without_copy_on_decode():
    pts = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    for fmt in (codec.MSGPACK, codec.JSON):
        obj, got = codec.decode(codec.encode({"points": pts, "n": 3}, fmt))
        assert got == fmt
        back = codec.unpack_array(obj["points"], dtype="float32", shape=(None, 3))
        np.testing.assert_array_equal(back, pts)
    obj, _ = codec.decode(codec.encode({"points": pts}))
    assert not codec.unpack_array(obj["points"]).flags.owndata


def test_empty_arrays_round_trip():
    for fmt in (codec.MSGPACK, codec.JSON):
        obj, _ = codec.decode(codec.encode({"points": np.zeros((0, 3), np.float32)}, fmt))
        assert codec.unpack_array(obj["points"], shape=(None, 3)).shape == (0, 3)


def test_bad_arrays_and_payloads_are_named():
    with pytest.raises(ValueError, match="need 12"):
        codec.unpack_array({"dtype": "float32", "shape": [3], "data": b"\0" * 8})
    with pytest.raises(ValueError, match="unsupported dtype"):
        codec.unpack_array({"dtype": "object", "shape": [1], "data": b"\0"})
    with pytest.raises(ValueError, match="expected shape"):
        codec.unpack_array(codec.pack_array(np.zeros((4, 2), np.float32)), shape=(None, 3))
    with pytest.raises(codec.DecodeError):
        codec.decode(b"{not json")
    assert codec.decode(b'{"a": 1}', "application/json")[1] == codec.JSON
    assert codec.decode(codec.encode({"a": 1}), None)[1] == codec.MSGPACK


def test_json_has_no_nan():
    out = json.loads(codec.encode({"x": float("nan")}, codec.JSON))
    assert out == {"x": None}


def test_rotations_and_pose_composition():
    rng = np.random.default_rng(1)
    rpy = rng.uniform(-1, 1, size=(50, 3))
    q = geo.quat_from_rpy(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    np.testing.assert_allclose(geo.rpy_from_quat(q), rpy, atol=1e-9)
    for i in range(5):
        np.testing.assert_allclose(geo.quat_from_rot_matrix(geo.rot_matrix_from_quat(q[i])) * np.sign(q[i, 3]),
                                   q[i], atol=1e-9)
    a = Pose.from_xyz_rpy(1, 2, 3, 0.1, 0.2, 0.3)
    b = Pose.from_xyz_rpy(-0.5, 0.4, 0.1, -0.2, 0.1, 1.0)
    c = a.compose(b)
    np.testing.assert_allclose(c.relative_to(a).position, b.position, atol=1e-9)
    np.testing.assert_allclose(a.compose(a.inverse()).position, 0, atol=1e-9)
    n = geo.normal_from_rpy(0.1, -0.2, 0.7)
    r, p = geo.rp_from_normal(n, 0.7)
    assert r == pytest.approx(0.1) and p == pytest.approx(-0.2)
    assert geo.wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    x, y, yaw = geo.to_world_2d(1, 1, 0.5, *geo.to_local_2d(1, 1, 0.5, 3.0, -2.0, 0.1))
    assert (x, y, yaw) == (pytest.approx(3.0), pytest.approx(-2.0), pytest.approx(0.1))


def test_data_model_round_trips_and_checks():
    feet = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0, yaw=math.pi / 2), separation=0.22)
    assert feet.left.pose.x == pytest.approx(-0.11) and feet.right.pose.x == pytest.approx(0.11)
    steps = [Step(0, feet.right.copy()), Step(1, feet.left.copy()), Step(3, feet.right.copy())]
    plan = StepPlan(id="p", start=feet, goal=feet, steps=steps, terrain_version=7)
    back = StepPlan.from_dict(codec.decode(codec.encode(plan.to_dict()))[0])
    assert back.terrain_version == 7 and [s.index for s in back.steps] == [0, 1, 3]
    ok, why = back.is_consistent()
    assert not ok and "jump from 1 to 3" in why
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(3, 0, 0))
    assert isinstance(StepPlanRequest.from_dict(req.to_dict()).goal, Pose)
    res = StepPlanResult(status=ErrorCode.NO_SOLUTION, message="blocked")
    assert StepPlanResult.from_dict(res.to_dict()).status == ErrorCode.NO_SOLUTION
    with pytest.raises(ValueError, match="finite"):
        Pose.from_dict({"position": [float("nan"), 0, 0]})
    with pytest.raises(ValueError, match=r"left or right|'left' or 'right'"):
        Feet.from_dict({"left": {"leg": "up", "pose": feet.left.pose.to_dict()}, "right": feet.right.to_dict()})
