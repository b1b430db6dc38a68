"""``footstep up --secure DIR --ros2``: the gateway runs under its own identity; a ROS node with the ``rosnode``
certificate maps, plans and walks through it, and nobody else gets anything of the ROS graph from it."""
from __future__ import annotations

import subprocess
import time

import pytest
import zenoh

from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import SessionOptions, open_session
from common.security import certs, zenoh_configs
from services.ros2 import types, wire
from tests.procs import free_port, spawn, stop
from tests.ros2.rospeer import ActionClient, RosPeer
from tests.ros2.test_gateway_e2e import feed_scans
from tests.security.conftest import raw_client
from tests.up_process import start_up, wait_running

DOMAIN = 5
NS = "footstep"


def ros_tokens(session: zenoh.Session) -> list[wire.Token]:
    return [wire.parse_token(str(r.ok.key_expr)) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**",
                                                                                    timeout=2.0) if r.ok]


def test_up_secure_ros2_serves_ros_nodes_only(tmp_path):
    d = tmp_path / "certs"
    ep = f"tls/127.0.0.1:{free_port()}"
    certs.init(d)
    zenoh_configs.write_all(d, d.resolve(), listen=[ep], connect=[ep], ros2_domains=[DOMAIN])
    proc, lines = start_up("--secure", str(d), "--ros2", "--ros2-domain", str(DOMAIN), "--listen", ep,
                           "--namespace", NS, "--state-dir", str(tmp_path / "state"))
    sessions: list[zenoh.Session] = []
    peer = None
    try:
        text = wait_running(proc, lines, 120)
        assert "up: params, terrain, planner, step_control, ros2" in text, text

        def session(identity: str) -> zenoh.Session:
            s = open_session(SessionOptions(connect=[ep], zenoh_config=str(d / f"{identity}.json5")))
            sessions.append(s)
            return s

        ros, op, viewer = session("rosnode"), session("operator"), session("viewer")
        operator = FootstepClient(op, NS)
        assert operator.request("ros2/status")["domain"] == DOMAIN

        # a ROS node sees the gateway in the graph and drives the robot through it
        gateway = [t for t in ros_tokens(ros) if t.node == "footstep"]
        assert {("SS", "/navigate_to_pose/_action/send_goal"), ("MS", "/points")} <= {(t.kind, t.name)
                                                                                     for t in gateway}
        peer = RosPeer(ros, DOMAIN)
        feed_scans(peer, operator)  # ROS PointCloud2 -> gateway -> terrain/points under the gateway's identity
        nav = ActionClient(peer, "/navigate_to_pose", types.NAVIGATE)
        time.sleep(0.5)
        gid, ok = nav.send(peer.T[f"{types.NAVIGATE}_Goal"](pose=peer.pose_stamped(0.6, 0.0), behavior_tree=""))
        assert ok
        status, result = nav.result(gid, timeout=60)
        assert status == 4, (status, result.error_code, result.error_msg)  # SUCCEEDED: planned and walked
        assert nav.status_time(gid, 4) > 0

        # anyone else: nothing of the ROS graph
        assert ros_tokens(viewer) == [] and ros_tokens(op) == []
        send_goal = next(t for t in gateway if t.name == "/navigate_to_pose/_action/send_goal")
        key = wire.data_key(DOMAIN, send_goal.name, types.NAVIGATE + "_SendGoal", send_goal.type_hash)
        request = peer.ts.serialize_cdr(peer.T[f"{types.NAVIGATE}_SendGoal_Request"](
            goal_id=nav.uuid(bytes(16)), goal=peer.T[f"{types.NAVIGATE}_Goal"](pose=peer.pose_stamped(0.6, 0.0),
                                                                              behavior_tree="")),
            f"{types.NAVIGATE}_SendGoal_Request")
        att = wire.Sequencer(bytes(16)).next()
        for s in (viewer, op):
            replies = list(s.get(key, payload=bytes(request), attachment=att, timeout=3.0))
            assert not [r for r in replies if r.ok], "a non-ROS identity reached the gateway's action"
        got: list = []
        sub = viewer.declare_subscriber(f"{DOMAIN}/**", lambda s: got.append(s))
        peer.publisher("/goal_pose", types.POSE)(peer.pose_stamped(0.0, 0.0))
        time.sleep(1.0)
        sub.undeclare()
        assert got == [], "a viewer received ROS traffic"
        # and a client without a certificate does not get in at all
        with pytest.raises(zenoh.ZError):
            raw_client(ep.replace("tls/", "tcp/"), None)
        with pytest.raises(zenoh.ZError):
            raw_client(ep, {"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True})
    finally:
        if peer is not None:
            peer.close()
        for s in sessions:
            s.close()
        rc = stop(proc, timeout=30)
    assert rc == 0, "".join(lines[-40:])


def test_up_secure_ros2_refuses_a_directory_that_does_not_cover_the_gateway(tmp_path):
    d = tmp_path / "certs"
    certs.init(d)
    zenoh_configs.write_all(d, d.resolve(), ros2_domains=[0])
    proc = spawn(["-m", "common.apps.cli", "up", "--secure", str(d), "--ros2", "--ros2-domain", "4"],
                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "--ros2-domain 4" in text, text
    (d / "ros2.json5").unlink()
    proc = spawn(["-m", "common.apps.cli", "up", "--secure", str(d), "--ros2"], stdout=subprocess.PIPE,
                 stderr=subprocess.STDOUT, text=True)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "ros2.json5" in text, text
