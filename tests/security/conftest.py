"""A secured deployment for the tests: certificates, a TLS-only router with access control, services as processes."""
from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
import zenoh

from common.runtime.teardown import release_all
from common.runtime.zenoh_session import SessionOptions, open_session
from common.security import certs, zenoh_configs
from tests.procs import free_port, spawn, stop, wait_alive, wait_port

NS = "footstep"


class SecureDeployment:
    """``footstep secure init`` output in a temp dir, a router on a free TLS port, and processes we started."""

    def __init__(self, root: Path):
        self.dir = root / "certs"
        self.state = root / "state"
        self.port = free_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        certs.init(self.dir)
        zenoh_configs.write_all(self.dir, self.dir.resolve(), listen=[self.endpoint], connect=[self.endpoint])
        self.procs: list[subprocess.Popen] = []
        self.sessions: list[zenoh.Session] = []

    def config(self, name: str) -> str:
        return str(self.dir / f"{name}.json5")

    def start_router(self) -> None:
        self.run(["-m", "common.runtime.router", "--zenoh-config", self.config("router")])
        wait_port(self.port, 15.0)

    def run(self, args: list[str], **kwargs) -> subprocess.Popen:
        kwargs.setdefault("stdout", subprocess.DEVNULL)
        kwargs.setdefault("stderr", subprocess.DEVNULL)
        proc = spawn(args, env={"FOOTSTEP_STATE_DIR": str(self.state)}, **kwargs)
        self.procs.append(proc)
        return proc

    def service(self, name: str, *extra: str) -> subprocess.Popen:
        return self.run(["-m", f"services.{name}", "--zenoh-config", self.config(name), "--namespace", NS, *extra])

    def session(self, identity: str) -> zenoh.Session:
        s = open_session(SessionOptions(mode="client", namespace=NS, zenoh_config=self.config(identity)))
        self.sessions.append(s)
        return s

    def close(self) -> None:
        release_all(self.sessions, "close")
        for p in reversed(self.procs):
            stop(p)


def raw_client(endpoint: str, tls: dict | None) -> zenoh.Session:
    """A client session that fails at once if it cannot connect (no waiting), with the given TLS settings."""
    cfg = {"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 0},
           "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0}}
    if tls is not None:
        cfg["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


@pytest.fixture(scope="module")
def secured():
    """Router plus the four services, each its own process under its own identity (walks 50x faster)."""
    root = Path(tempfile.mkdtemp(prefix="fs-secure-"))
    d = SecureDeployment(root)
    try:
        d.start_router()
        d.service("params", "--state-dir", str(d.state / "params"))
        d.service("terrain")
        d.service("planner")
        d.service("step_control", "--journal", str(d.state / "walk.journal"), "--param",
                  "simulation/speed_factor=0.02")
        op = d.session("operator")
        deadline = time.monotonic() + 60
        for name in ("params", "terrain", "planner", "step_control"):
            wait_alive(op, f"{NS}/alive/{name}", timeout=max(1.0, deadline - time.monotonic()))
        yield d
    finally:
        d.close()
        shutil.rmtree(root, ignore_errors=True)
