"""Separate hosts: a router and services each in its own network namespace, joined only by veth links.

A bridge-less star: the router namespace holds 10.77.0.1 on its loopback and one veth per host
(10.77.N.1/30 <-> 10.77.N.2/30); each host routes 10.77.0.1 through its link and has no route to any
other host, so every message goes through the router over a real (virtual) network. Needs root and
iproute2; the namespaces exist only for the test and are removed even when it fails.
"""
from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass, field

import pytest

from tests.procs import ROOT, stop

ROUTER_IP = "10.77.0.1"
ROUTER_EP = f"tcp/{ROUTER_IP}:7447"

pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux") or os.geteuid() != 0, reason="needs root on Linux"),
    pytest.mark.skipif(shutil.which("ip") is None, reason="needs iproute2's `ip` (apt-get install iproute2)"),
]


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ip ARGS``."""
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True, timeout=10)


@dataclass
class Star:
    """A router namespace and host namespaces, one veth link each, and the processes started in them."""

    tag: str = field(default_factory=lambda: f"fs{os.getpid()}")
    hosts: list[str] = field(default_factory=list)
    procs: list[subprocess.Popen] = field(default_factory=list)

    @property
    def router(self) -> str:
        return f"{self.tag}r"

    def create(self, n_hosts: int) -> None:
        """The router namespace with 10.77.0.1 on lo, then ``n_hosts`` hosts linked to it."""
        ip("netns", "add", self.router)
        ip("-n", self.router, "link", "set", "lo", "up")  # without lo up even local connects fail
        ip("-n", self.router, "addr", "add", f"{ROUTER_IP}/32", "dev", "lo")
        for i in range(1, n_hosts + 1):
            self.add_host(i)

    def add_host(self, i: int) -> None:
        """Host namespace ``i`` on 10.77.i.2/30, its veth peer 10.77.i.1 in the router namespace."""
        host, rside, hside = f"{self.tag}h{i}", f"{self.tag}r{i}", f"{self.tag}h{i}"
        ip("netns", "add", host)
        self.hosts.append(host)
        ip("link", "add", rside, "type", "veth", "peer", "name", hside)
        ip("link", "set", rside, "netns", self.router)
        ip("link", "set", hside, "netns", host)
        ip("-n", self.router, "addr", "add", f"10.77.{i}.1/30", "dev", rside)
        ip("-n", self.router, "link", "set", rside, "up")
        ip("-n", host, "link", "set", "lo", "up")
        ip("-n", host, "addr", "add", f"10.77.{i}.2/30", "dev", hside)
        ip("-n", host, "link", "set", hside, "up")
        ip("-n", host, "route", "add", f"{ROUTER_IP}/32", "via", f"10.77.{i}.1")

    def run(self, ns: str, args: list[str], **kwargs) -> subprocess.Popen:
        """Start ``python ARGS`` inside namespace ``ns`` from the repository root."""
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], cwd=ROOT, env=env,
                                start_new_session=True, **kwargs)
        self.procs.append(proc)
        return proc

    def client(self, ns: str, code: str, timeout: float = 60.0) -> dict:
        """Run a client snippet in ``ns`` with ``session`` open on the router; return the JSON it prints."""
        prelude = textwrap.dedent(f"""
            import json
            from common.runtime.client import request_once
            from common.runtime.zenoh_session import open_session, session_options
            from tests.procs import wait_alive
            session = open_session(session_options(connect={ROUTER_EP!r}, mode="client"))
        """)
        proc = self.run(ns, ["-c", prelude + textwrap.dedent(code)], stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE, text=True)
        out, err = proc.communicate(timeout=timeout)
        assert proc.returncode == 0, f"client in {ns} failed:\n{err[-3000:]}"
        return json.loads(out.strip().splitlines()[-1])

    def destroy(self) -> None:
        """Stop every process we started, then delete the namespaces (their veths go with them)."""
        for proc in reversed(self.procs):
            stop(proc)
        for ns in [*self.hosts, self.router]:
            ip("netns", "del", ns, check=False)


@pytest.fixture
def star():
    s = Star()
    try:
        s.create(2)
        s.run(s.router, ["-m", "common.runtime.router", "--listen", ROUTER_EP], stdout=subprocess.DEVNULL)
        yield s
    finally:
        s.destroy()
        assert not any(ns.startswith(s.tag) for ns in ip("netns", "list").stdout.split()), "namespace left behind"


def test_hosts_reach_only_the_router(star):
    host_a, host_b = star.hosts
    assert ip("-n", host_a, "route", "get", ROUTER_IP).returncode == 0
    assert ip("-n", host_a, "route", "get", "10.77.2.2", check=False).returncode != 0
    assert ip("-n", host_b, "route", "get", "10.77.1.2", check=False).returncode != 0
    assert ip("route", "get", "10.77.1.2", check=False).stdout.find(star.tag) == -1


def test_query_from_one_host_reaches_a_service_on_another_through_the_router(star):
    host_service, host_client = star.hosts
    star.run(host_service, ["-m", "tests.foundation.pose_service", "--connect", ROUTER_EP, "--namespace", "nsx"])
    reply = star.client(host_client, """
        import math
        wait_alive(session, "nsx/alive/pose_test", timeout=30)
        pose = {"position": [1.0, 2.0, 0.0], "orientation": [0.0, 0.0, math.sin(0.4), math.cos(0.4)]}
        good = request_once(session, "nsx/test/yaw", pose, timeout=10)
        try:
            request_once(session, "nsx/test/yaw", {"position": [1.0]}, timeout=10)
            bad = None
        except Exception as e:
            bad = getattr(e, "code", str(e))
        print(json.dumps({"yaw": good["yaw"], "bad": str(bad)}))
    """)
    assert reply["yaw"] == pytest.approx(0.8)
    assert "INVALID_REQUEST" in reply["bad"]



def importable(module: str) -> bool:
    """Whether ``module`` imports (the services are finished by others while this test exists)."""
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        return False


WALK = """
    import time
    from common.runtime.client import FootstepClient
    fs = FootstepClient(session, "nsx")
    assert not fs.wait_for(SERVICES, timeout=60), fs.alive()
    pose = lambda x, y: {"position": [x, y, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}
    start = {"left": {"leg": "left", "pose": pose(0.0, 0.11)}, "right": {"leg": "right", "pose": pose(0.0, -0.11)}}
    if "planner" in SERVICES:
        plan = fs.plan({"start": start, "goal": pose(1.0, 0.0), "mode": "2d", "max_planning_time": 5.0})["plan"]
    else:
        legs = [("right", -0.11), ("left", 0.11)] * 2
        plan = {"id": "hand", "start": start, "steps": [
            {"index": i, "foot": {"leg": leg, "pose": pose(0.2 * (i + 1), y)}, "step_duration": 0.5}
            for i, (leg, y) in enumerate(legs)]}
    fs.request("step_control/execute", {"plan": plan}, timeout=20)
    deadline, fb = time.monotonic() + 60, {}
    while time.monotonic() < deadline:
        fb = fs.request("step_control/command", {"command": "status"})["feedback"]
        if fb["state"] in ("FINISHED", "FAILED"):
            break
        time.sleep(0.2)
    print(json.dumps({"steps": len(plan["steps"]), "state": fb["state"], "last": fb["last_performed"]}))
"""


def test_plan_and_walk_with_every_service_on_its_own_host():
    if not (importable("services.params.service") and importable("services.step_control.service")):
        pytest.skip("params or step_control service cannot be imported yet")
    services = ["params", "step_control"] + (["planner"] if importable("services.planner.service") else [])
    s = Star()
    try:
        s.create(len(services) + 1)
        flags = ["--mode", "client", "--connect", ROUTER_EP, "--namespace", "nsx"]
        state = f"/tmp/{s.tag}-state"
        extra = {"params": ["--state-dir", f"{state}/params"],
                 "step_control": ["--journal", f"{state}/walk.journal", "--param", "simulation/speed_factor=0.02"],
                 "planner": []}
        s.run(s.router, ["-m", "common.runtime.router", "--listen", ROUTER_EP], stdout=subprocess.DEVNULL)
        for host, name in zip(s.hosts, services):
            s.run(host, ["-m", f"services.{name}", *flags, *extra[name]])
        result = s.client(s.hosts[-1], f"SERVICES = {services!r}\n" + textwrap.dedent(WALK), timeout=180)
        assert result["steps"] >= 3
        assert result["state"] == "FINISHED"
        assert result["last"] == result["steps"] - 1
    finally:
        s.destroy()
        shutil.rmtree(f"/tmp/{s.tag}-state", ignore_errors=True)


def test_demo_across_hosts():
    """The demo flow with the router, each service and the demo (with its simulated sensor) on six hosts."""
    services = ["params", "terrain", "planner", "step_control"]
    s = Star()
    try:
        s.create(len(services) + 1)
        state = f"/tmp/{s.tag}-state"
        flags = ["--connect", ROUTER_EP, "--namespace", "nsdemo"]
        extra = {"params": ["--state-dir", f"{state}/params"], "step_control": ["--journal", f"{state}/walk.journal"],
                 "terrain": [], "planner": []}
        s.run(s.router, ["-m", "common.runtime.router", "--listen", ROUTER_EP], stdout=subprocess.DEVNULL)
        for host, name in zip(s.hosts, services):
            s.run(host, ["-m", f"services.{name}", *flags, *extra[name]], stdout=subprocess.DEVNULL,
                  stderr=subprocess.DEVNULL)
        demo = s.run(s.hosts[-1], ["-m", "common.apps.cli", "demo", *flags, "--scenario", "mixed", "--speed", "0.3",
                                   "--state-dir", f"{state}/demo"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                     text=True)
        out, _ = demo.communicate(timeout=300)
        assert demo.returncode == 0, out[-4000:]
        assert "using the services behind tcp/10.77.0.1:7447" in out
        assert "stitched a new plan" in out and "footstep demo: reached the goal" in out, out[-4000:]
    finally:
        s.destroy()
        shutil.rmtree(f"/tmp/{s.tag}-state", ignore_errors=True)
