"""A queryable in one process, clients in this one, over a real Zenoh router on loopback."""
import json
import math

import msgpack
import pytest
import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.runtime.client import request_once
from tests.procs import spawn, stop, wait_alive

POSE = {"position": [1.0, 2.0, 0.0], "orientation": [0.0, 0.0, math.sin(0.25), math.cos(0.25)]}


@pytest.fixture
def pose_service(router):
    proc = spawn(["-m", "tests.foundation.pose_service", "--connect", router.endpoint, "--namespace", "t1"])
    client = router.session()
    wait_alive(client, "t1/alive/pose_test")
    yield client
    client.close()
    stop(proc)


def _get(session, payload, encoding=None):
    kw = {"payload": payload, "timeout": 5.0}
    if encoding:
        kw["encoding"] = zenoh.Encoding(encoding)
    replies = list(session.get("t1/test/yaw", **kw))
    assert len(replies) == 1
    return replies[0]


def test_msgpack_request_gets_msgpack_answer(pose_service):
    r = _get(pose_service, msgpack.packb(POSE), "application/msgpack")
    assert r.ok is not None
    assert "msgpack" in str(r.ok.encoding)
    assert msgpack.unpackb(r.ok.payload.to_bytes())["yaw"] == pytest.approx(0.5)


def test_plain_json_string_gets_json_answer(pose_service):
    r = _get(pose_service, json.dumps(POSE))
    assert r.ok is not None
    assert "json" in str(r.ok.encoding)
    assert json.loads(r.ok.payload.to_string())["yaw"] == pytest.approx(0.5)


def test_malformed_and_invalid_requests_get_errors_and_service_goes_on(pose_service):
    r = _get(pose_service, b"\xc1\xc1garbage", "application/msgpack")
    assert r.err is not None
    err = codec.decode(r.err.payload.to_bytes(), str(r.err.encoding))[0]["error"]
    assert err["code"] == "INVALID_REQUEST" and "malformed" in err["message"]

    r = _get(pose_service, json.dumps({"position": [1.0, "x", 0.0]}))
    err = json.loads(r.err.payload.to_string())["error"]
    assert err["code"] == "INVALID_REQUEST"
    assert err["path"] == "/position/1"

    r = _get(pose_service, json.dumps({"orientation": [0, 0, 0, 1]}))
    err = json.loads(r.err.payload.to_string())["error"]
    assert "position" in err["message"]

    with pytest.raises(ServiceError) as e:
        request_once(pose_service, "t1/test/yaw", {"position": [float("nan"), 0.0, 0.0]})
    assert e.value.code == ErrorCode.INVALID_REQUEST and e.value.path == "/position/0"

    reply = request_once(pose_service, "t1/test/yaw", POSE)
    assert reply["yaw"] == pytest.approx(0.5)
    assert reply["answered"] == 1, "invalid requests must never reach the handler"


def test_request_to_nobody_is_a_clear_error(router):
    s = router.session()
    try:
        with pytest.raises(ServiceError) as e:
            request_once(s, "nobody/here", {"a": 1}, timeout=1.0)
        assert e.value.code == ErrorCode.TIMEOUT
    finally:
        s.close()
