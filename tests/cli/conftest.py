"""A live stack for the CLI tests: a loopback router and the four services, each its own process."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.polling import wait_until
from tests.procs import ROOT, Router, spawn, stop, wait_alive

NS = "clitest"
SERVICES = ("params", "terrain", "planner", "step_control")


class Stack:
    def __init__(self, router: Router, session, procs):
        self.router, self.session, self.procs = router, session, procs
        self.endpoint = router.endpoint

    def cli(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        """``footstep ARGS`` against this stack."""
        return subprocess.run([sys.executable, "-m", "common.apps.cli", *args, "--connect", self.endpoint,
                               "--namespace", NS], cwd=ROOT, capture_output=True, text=True, timeout=timeout)

    def cli_json(self, *args: str, timeout: float = 60) -> tuple[int, dict]:
        r = self.cli(*args, "--json", timeout=timeout)
        try:
            return r.returncode, json.loads(r.stdout)
        except json.JSONDecodeError:
            raise AssertionError(f"not JSON: {r.stdout!r} {r.stderr[-2000:]}") from None

    def start_cli(self, *args: str) -> subprocess.Popen:
        """``footstep ARGS`` in the background (its own process group, stdout and stderr piped)."""
        return spawn(["-m", "common.apps.cli", *args, "--connect", self.endpoint, "--namespace", NS],
                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)

    def ahead(self, dx: float) -> tuple[str, str, str]:
        """``--goal`` values ``dx`` metres ahead of where the robot stands now (yaw 0), as strings."""
        from common.model import codec
        from common.model.messages import Feet
        sample = next(iter(self.session.get(f"{NS}/step_control/command", payload=codec.encode(
            {"command": "status"}), timeout=5)))  # settles the connection before listening
        assert sample.ok is not None
        got: list = []
        sub = self.session.declare_subscriber(f"{NS}/robot/feet", lambda s: got.append(s.payload.to_bytes()))
        try:
            deadline = time.monotonic() + 10
            while not got and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            sub.undeclare()
        assert got, "no robot/feet"
        feet = Feet.from_dict(codec.decode(got[-1])[0])
        x = (feet.left.pose.x + feet.right.pose.x) / 2
        y = (feet.left.pose.y + feet.right.pose.y) / 2
        return f"{x + dx:.3f}", f"{y:.3f}", "0"

    def walk_state(self) -> dict:
        from common.runtime.client import FootstepClient
        return FootstepClient(self.session, NS).request("step_control/command", {"command": "status"})["feedback"]

    def wait_walk(self, predicate, timeout: float = 20.0) -> dict:
        return wait_until(self.walk_state, timeout, "walk state", 0.05, accept=predicate)


@pytest.fixture(scope="package")
def stack(tmp_path_factory):
    router = Router()
    state = tmp_path_factory.mktemp("clistate")
    common = ["--connect", router.endpoint, "--namespace", NS]
    procs = [spawn(["-m", "services.params", *common, "--state-dir", str(state / "params")],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             spawn(["-m", "services.terrain", *common], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             spawn(["-m", "services.planner", *common], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             spawn(["-m", "services.step_control", *common, "--journal", str(state / "sc.journal"),
                    "--param", "simulation/speed_factor=0.4"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    session = router.session(namespace=NS)
    try:
        for name in SERVICES:
            wait_alive(session, f"{NS}/alive/{name}", timeout=60)
        yield Stack(router, session, procs)
    finally:
        session.close()
        for p in procs:
            stop(p)
        router.stop()
