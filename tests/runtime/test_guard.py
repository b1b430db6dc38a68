"""The decode guard and the key-space table: hostile payloads get INVALID_REQUEST, never a crash or INTERNAL."""
import json
import math

import msgpack
import pytest

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.runtime import guard, keyspace
from common.runtime.client import request_once
from tests.foundation.test_messaging import POSE, pose_service  # noqa: F401 (fixture)

HOSTILE = [
    b"[" * 50000,
    b"{\"a\":" * 20000,
    b"\x91" * 50000,                      # msgpack arrays nested 50k deep
    json.dumps({"position": [1e400, 0, 0]}).encode(),
    msgpack.packb({"position": [math.inf, 0.0, 0.0]}),
    b"\xc1\xc1\xc1",
    json.dumps({"n": 2 ** 70}).encode(),
]


@pytest.mark.parametrize("payload", HOSTILE)
def test_hostile_payloads_are_invalid_requests(payload):
    with pytest.raises(ServiceError) as e:
        guard.decode_payload(payload, None, limit=1 << 20, key="t/x")
    assert e.value.code == ErrorCode.INVALID_REQUEST
    assert len(e.value.message) <= 260


def test_size_is_checked_before_the_payload_is_copied():
    class NoCopy:
        def __len__(self):
            return 10 ** 9

        def to_bytes(self):
            raise AssertionError("an oversized payload must not be copied")

    with pytest.raises(ServiceError) as e:
        guard.decode_payload(NoCopy(), None, limit=1024, key="t/x")
    assert "exceeds the limit of 1024 bytes" in e.value.message


def test_depth_limit_names_the_path_and_allows_real_messages():
    deep: dict = {}
    node = deep
    for _ in range(guard.MAX_DEPTH + 2):
        node["k"] = {}
        node = node["k"]
    with pytest.raises(ServiceError) as e:
        guard.check_structure(deep)
    assert e.value.path.startswith("/k/k/k")
    plan = {"steps": [{"foot": {"pose": {"position": [0.0, 0.0, 0.0]}}, "data": {"hull": [[0.0, 1.0]]}}]}
    guard.check_structure(plan)


def test_error_messages_never_echo_more_than_200_characters_of_input():
    err = ServiceError(ErrorCode.INVALID_REQUEST, "unknown set " + "x" * 100_000)
    assert len(err.message) < 260 and err.message.endswith("more characters)")
    assert len(guard.shorten("y" * 1000)) < 240


def test_every_declared_key_has_a_table_entry():
    """Every key a service declares is in the key space, so its limit (and its access rule) exist."""
    for suffix in ("terrain/points", "terrain/update", "terrain/map", "terrain/query", "terrain/save",
                   "terrain/load", "terrain/status", "planner/plan", "planner/feedback", "planner/cancel",
                   "planner/edit_step", "planner/update_plan", "planner/stitch", "planner/replan",
                   "planner/status", "params/sets/*", "params/sets/default", "params/update", "params/activate",
                   "params/active/*", "params/active/planner", "step_control/execute", "step_control/command",
                   "step_control/feedback", "step_control/bridge/done", "robot/feet", "alive/planner"):
        assert keyspace.spec(suffix).max_bytes > 0
    with pytest.raises(keyspace.UnknownKey):
        keyspace.spec("planner/fly")
    assert keyspace.max_bytes("params/update") < 2 * keyspace.MIB


def test_hostile_payloads_over_zenoh_get_invalid_request_and_the_service_goes_on(pose_service):  # noqa: F811
    for payload in HOSTILE + [b"0" * (2 << 20)]:
        replies = list(pose_service.get("t1/test/yaw", payload=payload, timeout=5.0))
        assert len(replies) == 1 and replies[0].err is not None, payload[:20]
        body, _ = codec.decode(replies[0].err.payload.to_bytes(), str(replies[0].err.encoding))
        assert body["error"]["code"] == "INVALID_REQUEST", body
        assert len(body["error"]["message"]) <= 260
    assert request_once(pose_service, "t1/test/yaw", POSE)["answered"] == 1
