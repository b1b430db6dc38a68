"""Mutual TLS and per-identity access control, with a real router and each service in its own process."""
from __future__ import annotations

import socket
import ssl
import time

import pytest
import zenoh

from common.model.errors import ServiceError
from common.runtime.client import FootstepClient, request_once
from tests.procs import stop
from tests.security.conftest import NS, raw_client

POSE = (lambda x, y: {"position": [x, y, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]})
START = {"left": {"leg": "left", "pose": POSE(0.0, 0.11)}, "right": {"leg": "right", "pose": POSE(0.0, -0.11)}}


def hand_plan(n: int = 6, plan_id: str = "hand") -> dict:
    legs = [("right", -0.11), ("left", 0.11)] * (n // 2)
    return {"id": plan_id, "start": START, "steps": [
        {"index": i, "foot": {"leg": leg, "pose": POSE(0.2 * (i + 1), y)}, "step_duration": 0.5}
        for i, (leg, y) in enumerate(legs)]}


def denied(session: zenoh.Session, suffix: str, request=None) -> str:
    """The error a request gets (the router drops a denied query: nobody answers)."""
    with pytest.raises(ServiceError) as e:
        request_once(session, f"{NS}/{suffix}", request, timeout=3.0)
    return e.value.code.value if hasattr(e.value.code, "value") else str(e.value.code)


def current_feet(op: FootstepClient) -> dict:
    """The robot's feet as step_control publishes them (operators may read robot/feet)."""
    from common.model import codec
    sub = op.session.declare_subscriber(f"{NS}/robot/feet", zenoh.handlers.RingChannel(1))
    try:
        deadline = time.monotonic() + 10
        while (sample := sub.try_recv()) is None:
            assert time.monotonic() < deadline, "no robot/feet within 10 s"
            time.sleep(0.05)
        return codec.decode(sample.payload.to_bytes(), str(sample.encoding))[0]
    finally:
        sub.undeclare()


def state(op: FootstepClient) -> str:
    return op.request("step_control/status")["state"]


def wait_state(op: FootstepClient, wanted: set[str], timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    st = state(op)
    while st not in wanted and time.monotonic() < deadline:
        time.sleep(0.1)
        st = state(op)
    return st


def test_client_without_a_certificate_cannot_connect(secured):
    with pytest.raises(zenoh.ZError):
        raw_client(secured.endpoint, {"root_ca_certificate": str(secured.dir / "ca.pem")})


def test_plain_tcp_to_the_tls_port_fails(secured):
    with pytest.raises(zenoh.ZError):
        raw_client(f"tcp/127.0.0.1:{secured.port}", None)


def test_a_certificate_from_another_ca_is_refused(secured, tmp_path):
    from common.security import certs
    certs.init(tmp_path, names=("operator",))
    with pytest.raises(zenoh.ZError):
        raw_client(secured.endpoint, {"root_ca_certificate": str(secured.dir / "ca.pem"), "enable_mtls": True,
                                      "connect_certificate": str(tmp_path / "operator.pem"),
                                      "connect_private_key": str(tmp_path / "operator-key.pem")})


def test_the_router_speaks_tls_only_and_asks_for_a_client_certificate(secured):
    ctx = ssl.create_default_context(cafile=str(secured.dir / "ca.pem"))
    with socket.create_connection(("127.0.0.1", secured.port), timeout=5) as raw:
        with ctx.wrap_socket(raw, server_hostname="localhost") as tls:
            assert tls.getpeercert()["subject"] == ((("commonName", "router"),),)
            tls.settimeout(5)
            with pytest.raises((ssl.SSLError, ConnectionError, OSError)):
                tls.sendall(b"\x00" * 64)  # TLS 1.3: the missing client certificate is refused on first use
                assert tls.recv(1) == b""  # or the router just closes the connection
                raise ConnectionError("closed")


def test_viewer_reads_but_cannot_execute_activate_or_update(secured):
    viewer = FootstepClient(secured.session("viewer"), NS)
    op = FootstepClient(secured.session("operator"), NS)
    assert sorted(viewer.alive()) == ["params", "planner", "step_control", "terrain"]
    assert viewer.request("planner/status")["parameter_set"]
    assert viewer.request("step_control/status")["state"] in ("READY", "FINISHED", "FAILED")
    assert "version" in viewer.request("terrain/status")
    assert viewer.request("params/sets/default")["name"] == "default"
    before_active = op.request("params/active/planner")["parameter_set"]["name"]
    before_state = state(op)

    vs = viewer.session
    assert denied(vs, "step_control/execute", {"plan": hand_plan(plan_id="viewer")}) == "TIMEOUT"
    assert denied(vs, "params/activate", {"role": "planner", "name": "fast"}) == "TIMEOUT"
    assert denied(vs, "params/update", {"name": "viewer_set", "params": {"plugin_set": "default"}}) == "TIMEOUT"
    assert denied(vs, "step_control/emergency_stop") == "TIMEOUT"
    assert denied(vs, "planner/plan", {"start": START, "goal": POSE(1.0, 0.0), "mode": "2d"}) == "TIMEOUT"

    time.sleep(0.5)
    assert state(op) == before_state
    assert op.request("step_control/status")["feedback"].get("plan_id") != "viewer"
    assert op.request("params/active/planner")["parameter_set"]["name"] == before_active
    with pytest.raises(ServiceError, match=r"NOT_FOUND|no parameter set"):
        op.request("params/sets/viewer_set")


def test_operator_plans_activates_and_executes(secured):
    op = FootstepClient(secured.session("operator"), NS)
    out = op.request("params/activate", {"role": "planner", "name": "default"})
    assert out["parameter_set"]["name"] == "default"
    result = op.plan({"start": START, "goal": POSE(1.0, 0.0), "mode": "2d", "max_planning_time": 5.0}, timeout=30)
    plan = result["plan"]
    assert len(plan["steps"]) >= 3
    assert wait_state(op, {"READY", "FINISHED", "FAILED"}) != "ACTIVE"
    reply = op.request("step_control/execute", {"plan": plan}, timeout=20)
    assert reply["accepted"] is True
    assert wait_state(op, {"FINISHED", "FAILED"}, 60) == "FINISHED"


def test_robot_publishes_points_and_emergency_stops_but_cannot_activate(secured):
    op = FootstepClient(secured.session("operator"), NS)
    received = op.request("terrain/status")["scans_received"]
    sensor = secured.run(["-m", "services.terrain.sim_sensor", "--zenoh-config", secured.config("robot"),
                          "--namespace", NS, "--scenario", "flat", "--rate", "5"])
    deadline = time.monotonic() + 60
    while op.request("terrain/status")["scans_received"] < received + 3 and time.monotonic() < deadline:
        assert sensor.poll() is None, "the robot's simulated sensor exited"
        time.sleep(0.2)
    stop(sensor)
    assert op.request("terrain/status")["scans_received"] >= received + 3
    deadline = time.monotonic() + 30  # the planner follows the map through terrain/update (its own rights)
    while op.request("planner/status")["terrain_version"] < 1 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert op.request("planner/status")["terrain_version"] >= 1

    robot = secured.session("robot")
    before = op.request("params/active/planner")["parameter_set"]["name"]
    assert denied(robot, "params/activate", {"role": "planner", "name": "fast"}) == "TIMEOUT"
    assert denied(robot, "step_control/execute", {"plan": hand_plan(plan_id="robot")}) == "TIMEOUT"
    assert denied(robot, "step_control/command", {"command": "pause"}) == "TIMEOUT"
    assert op.request("params/active/planner")["parameter_set"]["name"] == before

    assert wait_state(op, {"READY", "FINISHED", "FAILED"}) != "ACTIVE"
    feet = current_feet(op)
    x, y = feet["left"]["pose"]["position"][0], (feet["left"]["pose"]["position"][1] - 0.11)
    slow = op.plan({"goal": POSE(x + 2.0, y), "mode": "2d", "max_planning_time": 5.0}, timeout=30)["plan"]
    for s in slow["steps"]:
        s["step_duration"] = 10.0
    assert op.request("step_control/execute", {"plan": slow}, timeout=20)["accepted"]
    assert wait_state(op, {"ACTIVE"}, 10) == "ACTIVE"
    viewer = secured.session("viewer")
    for wildcard in (f"{NS}/**", f"{NS}/step_control/*", "**"):  # a wildcard must not reach the stop key
        assert [r for r in viewer.get(wildcard, timeout=2.0) if r.ok is not None] == []
    assert state(op) == "ACTIVE"
    stopped = request_once(robot, f"{NS}/step_control/emergency_stop", timeout=5.0)
    assert stopped["state"] == "FAILED"
    assert state(op) == "FAILED"


def test_an_operator_cannot_store_a_set_over_one_megabyte(secured):
    op = FootstepClient(secured.session("operator"), NS)
    big = {"plugin_set": "default", "custom": {"blob": "x" * 1_050_000}}  # under the request limit, over the set limit
    with pytest.raises(ServiceError) as e:
        op.request("params/update", {"name": "huge", "params": big}, timeout=20)
    assert e.value.code.value == "INVALID_REQUEST" and "limit is 1048576" in e.value.message
    assert len(e.value.message) < 300
    with pytest.raises(ServiceError, match=r"NOT_FOUND|no parameter set"):
        op.request("params/sets/huge")
    assert not (secured.state / "params" / "sets" / "huge.json").exists()


def test_the_robot_bridge_walks_the_steps_on_its_own_keys(secured):
    """step_control's Zenoh bridge sends each step to the robot identity, which reports it done."""
    from common.model import codec
    op = FootstepClient(secured.session("operator"), NS)
    robot = secured.session("robot")
    done: list[int] = []

    def on_step(sample: zenoh.Sample) -> None:
        msg, _ = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
        done.append(int(msg["index"]))
        robot.put(f"{NS}/step_control/bridge/done", codec.encode({"index": msg["index"], "ok": True}))

    sub = robot.declare_subscriber(f"{NS}/step_control/bridge/step", on_step)
    try:
        assert wait_state(op, {"READY", "FINISHED", "FAILED"}) != "ACTIVE"
        op.request("params/activate", {"role": "step_control", "name": "step_control_bridge"})
        deadline = time.monotonic() + 20
        controller = lambda: op.request("step_control/status")["feedback"]["controller"]
        while "bridge" not in controller() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "bridge" in controller()
        feet = current_feet(op)
        x, y = feet["left"]["pose"]["position"][0], feet["left"]["pose"]["position"][1] - 0.11
        plan = op.plan({"goal": POSE(x + 0.6, y), "mode": "2d", "max_planning_time": 5.0}, timeout=30)["plan"]
        assert op.request("step_control/execute", {"plan": plan}, timeout=20)["accepted"]
        assert wait_state(op, {"FINISHED", "FAILED"}, 60) == "FINISHED"
        assert done == [s["index"] for s in plan["steps"]]
    finally:
        sub.undeclare()
        op.request("params/activate", {"role": "step_control", "name": "step_control"})
