"""A mesh of two routers carries a plan request and its feedback end to end: the robot's services on one router
(``footstep up --router-connect``), the operator's client on the other (``footstep router --connect``), open and
under TLS with access control on both routers (``footstep secure init --mesh-listen``)."""
import subprocess
import time

import pytest

from common.model import codec
from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import SessionOptions, open_session, session_options
from common.security import certs, zenoh_configs
from tests.procs import free_port, spawn, stop, wait_alive, wait_port

pytestmark = pytest.mark.timeout(240)


def walk(rid: str) -> dict:
    return StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22),
                           mode="2d", max_planning_time=1.0, id=rid).to_dict()


def plan_with_feedback(client: FootstepClient, rid: str) -> tuple[dict, list]:
    feedback: list = []
    sub = client.session.declare_subscriber(client.key("planner/feedback"),
                                            lambda s: feedback.append(codec.decode(s.payload.to_bytes())[0]))
    try:
        res = client.plan(walk(rid))
        deadline = time.monotonic() + 5.0  # the end-of-request message follows the reply
        while not any(f.get("done") for f in feedback) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        sub.undeclare()
    return res, [f for f in feedback if f.get("id") == rid]


def test_plan_and_feedback_through_two_routers(router, tmp_path):
    ns = "mesh"
    port_b = free_port()
    ep_b = f"tcp/127.0.0.1:{port_b}"
    procs = [spawn(["-m", "common.apps.cli", "router", "--listen", ep_b, "--connect", router.endpoint],
                   stdout=subprocess.DEVNULL)]
    wait_port(port_b)
    procs.append(spawn(["-m", "common.apps.cli", "up", "--router-connect", router.endpoint, "--namespace", ns,
                        "--state-dir", str(tmp_path / "state"), "--log-dir", str(tmp_path / "logs")],
                       stdout=subprocess.DEVNULL))
    operator = open_session(session_options(connect=ep_b, namespace=ns))
    try:
        client = FootstepClient(operator, ns)
        assert client.wait_for(["params", "terrain", "planner", "step_control"], 120) == []
        res, fb = plan_with_feedback(client, "through-mesh")
        assert res["ok"] and res["plan"]["id"] == "through-mesh" and len(res["plan"]["steps"]) >= 5
        assert any("plan" in f for f in fb) and any(f.get("done") for f in fb), fb
        # the services run on the first router only: up started none of its own
        assert not (tmp_path / "logs" / "router.log").exists()
    finally:
        operator.close()
        for p in reversed(procs):
            stop(p, timeout=20)


def test_a_secured_mesh_checks_each_client_on_its_own_router(tmp_path):
    cert_dir = tmp_path / "certs"
    port_a, port_b = free_port(), free_port()
    ep_a, ep_b = f"tls/127.0.0.1:{port_a}", f"tls/127.0.0.1:{port_b}"
    certs.init(cert_dir)
    zenoh_configs.write_all(cert_dir, cert_dir.resolve(), listen=[ep_a], connect=[ep_a], mesh_listen=[ep_b])
    cfg = lambda name: str(cert_dir / f"{name}.json5")
    procs = [spawn(["-m", "common.runtime.router", "--zenoh-config", cfg("router")], stdout=subprocess.DEVNULL)]
    wait_port(port_a)
    procs.append(spawn(["-m", "common.runtime.router", "--zenoh-config", cfg("mesh-router")],
                       stdout=subprocess.DEVNULL))
    wait_port(port_b)
    procs.append(spawn(["-m", "services.planner", "--zenoh-config", cfg("planner"), "--namespace", "footstep"],
                       stdout=subprocess.DEVNULL))
    sessions = []

    def on_b(identity):
        s = open_session(SessionOptions(mode="client", namespace="footstep", zenoh_config=cfg(identity),
                                        connect=[ep_b]))
        sessions.append(s)
        return s
    try:
        op = on_b("operator")
        wait_alive(op, "footstep/alive/planner", 90)
        res, fb = plan_with_feedback(FootstepClient(op, "footstep"), "tls-mesh")
        assert res["ok"] and len(res["plan"]["steps"]) >= 5
        assert any(f.get("done") for f in fb), fb
        # the viewer may watch feedback but not plan: its router refuses the query
        viewer = FootstepClient(on_b("viewer"), "footstep")
        t0 = time.monotonic()
        with pytest.raises(ServiceError):
            viewer.request("planner/plan", walk("denied"), timeout=3.0)
        assert time.monotonic() - t0 < 4.0
        assert viewer.request("planner/status", timeout=5.0)["parameter_set"] == "default"  # reads pass
    finally:
        for s in sessions:
            s.close()
        for p in reversed(procs):
            stop(p)
