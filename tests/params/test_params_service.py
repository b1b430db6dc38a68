"""The params service over real Zenoh, in its own process."""
import json
import os
import signal
import time

import msgpack
import pytest

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.runtime.client import request_once
from tests.procs import spawn, stop, wait_alive

NS = "ptest"


@pytest.fixture
def config_root(tmp_path):
    root = tmp_path / "config"
    (root / "params").mkdir(parents=True)
    (root / "plugin_sets").mkdir()
    (root / "plugin_sets" / "p.yaml").write_text("plugin_sets:\n  default: {}\n  rtr: {}\n  terrain_default: {}\n")
    (root / "params" / "sets.yaml").write_text(
        "parameter_sets:\n"
        "  default:\n    plugin_set: default\n    foot: {size: {x: 0.26, y: 0.14}}\n"
        "  rtr:\n    inherit: default\n    plugin_set: rtr\n"
        "  terrain:\n    plugin_set: terrain_default\n    resolution: 0.02\n")
    return root


class ParamsProc:
    def __init__(self, router, config_root, state):
        self.args = ["-m", "services.params", "--connect", router.endpoint, "--namespace", NS,
                     "--state-dir", str(state)]
        self.env = {"FOOTSTEP_CONFIG": str(config_root)}
        self.router = router
        self.start()

    def start(self):
        self.proc = spawn(self.args, env=self.env)
        s = self.router.session()
        wait_alive(s, f"{NS}/alive/params")
        s.close()

    def kill9(self):
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(5)

    def stop(self):
        stop(self.proc)


@pytest.fixture
def params(router, config_root, tmp_path):
    p = ParamsProc(router, config_root, tmp_path / "state")
    s = router.session()
    yield s, p
    s.close()
    p.stop()


def q(session, key, req=None, fmt=codec.MSGPACK):
    return request_once(session, f"{NS}/{key}", req, timeout=5.0, fmt=fmt)


def q_after_restart(session, key, req=None, wait=5.0):
    """``q`` right after a restart: its token can be seen a moment before this session's queries reach the new
    queryable (seen once in CI: zero replies), so "nobody answers" is retried for a few seconds."""
    deadline = time.monotonic() + wait
    while True:
        try:
            return q(session, key, req)
        except ServiceError as e:
            if "nobody answers" not in e.message or time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_get_list_update_activate(params):
    s, _ = params
    ps = q(s, "params/sets/rtr")
    assert ps["params"]["plugin_set"] == "rtr" and ps["params"]["foot"]["size"]["x"] == 0.26
    names = sorted(str(r.ok.key_expr).rsplit("/", 1)[-1] for r in s.get(f"{NS}/params/sets/*", timeout=5) if r.ok)
    assert {"default", "rtr", "terrain"} <= set(names)  # this test's layer, over the shipped sets it replaces

    got = []
    s.declare_subscriber(f"{NS}/params/active/planner", lambda smp: got.append(msgpack.unpackb(smp.payload.to_bytes())))
    reply = q(s, "params/activate", {"role": "planner", "name": "rtr"})
    assert reply["parameter_set"]["name"] == "rtr"
    late = q(s, "params/active/planner")
    assert late["parameter_set"]["name"] == "rtr"

    upd = q(s, "params/update", {"name": "rtr", "params": {"plugin_set": "rtr", "step": {"swing_height": 0.2}}, "revision": 0,
                                  "merge": True})
    assert upd["parameter_set"]["revision"] == 1 and upd["active_for"] == ["planner"]
    with pytest.raises(ServiceError) as e:
        q(s, "params/update", {"name": "rtr", "params": {"plugin_set": "rtr"}, "revision": 0})
    assert e.value.code == ErrorCode.CONFLICT
    assert q(s, "params/sets/rtr")["revision"] == 1
    import time
    deadline = time.time() + 3
    revisions = lambda: sorted({m["parameter_set"]["revision"] for m in got if m["parameter_set"]["name"] == "rtr"})
    while revisions() != [0, 1] and time.time() < deadline:
        time.sleep(0.05)
    assert revisions() == [0, 1]


def test_bad_input_changes_nothing_and_service_lives(params):
    s, _ = params
    before = q(s, "params/sets/default")
    bad = [
        ({"name": "default", "params": {"plugin_set": "nope"}}, ErrorCode.INVALID_PARAMETERS, "nope"),
        ({"name": "default"}, ErrorCode.INVALID_REQUEST, "params"),
        ({"name": "../../etc", "params": {}}, ErrorCode.INVALID_REQUEST, "/name"),
        ({"name": "default", "params": {}, "revision": "one"}, ErrorCode.INVALID_REQUEST, "/revision"),
        ({"name": "default", "params": {"x": float("nan")}}, ErrorCode.INVALID_REQUEST, "non-finite"),
    ]
    for req, code, text in bad:
        with pytest.raises(ServiceError) as e:
            q(s, "params/update", req)
        assert e.value.code == code, req
        assert text in str(e.value), (req, str(e.value))
    with pytest.raises(ServiceError) as e:
        q(s, "params/activate", {"role": "planner", "name": "unknown_set"})
    assert e.value.code == ErrorCode.NOT_FOUND and "unknown_set" in e.value.message
    with pytest.raises(ServiceError) as e:
        q(s, "params/activate", {"role": "pilot", "name": "default"})
    assert e.value.code == ErrorCode.INVALID_REQUEST
    r = list(s.get(f"{NS}/params/update", payload=b"\xc1\xff\x00", timeout=5))
    assert codec.decode(r[0].err.payload.to_bytes())[0]["error"]["code"] == "INVALID_REQUEST"
    r = list(s.get(f"{NS}/params/update", payload=b"{" + b" " * (70 * 1024 * 1024), timeout=10))
    assert "exceeds" in json.loads(r[0].err.payload.to_bytes())["error"]["message"]
    assert q(s, "params/sets/default") == before
    assert q(s, "params/sets/default", fmt=codec.JSON) == before


def test_update_survives_kill_9_right_after_reply(params):
    s, proc = params
    for i in range(5):
        q(s, "params/update", {"name": f"new{i}", "params": {"inherit": "default", "step": {"swing_height": 0.1 * i}}, "revision": 0})
        q(s, "params/activate", {"role": "terrain", "name": f"new{i}"})
        proc.kill9()
        proc.start()
        got = q_after_restart(s, f"params/sets/new{i}")
        assert got["params"]["step"]["swing_height"] == pytest.approx(0.1 * i) and got["revision"] == 1
        assert got["params"]["foot"]["size"]["y"] == 0.14
        assert q(s, "params/active/terrain")["parameter_set"]["name"] == f"new{i}"
