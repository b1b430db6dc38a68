"""Fixtures that run the step_control service as a subprocess on a loopback router."""
from __future__ import annotations

import itertools
import subprocess
import time

import msgpack
import pytest

from services.step_control.controller_plugins import StepControllerPlugin
from services.step_control.executor_params import ExecutorParams
from services.step_control.state_machine import StepExecutor
from tests.polling import wait_until
from tests.procs import spawn, stop, wait_alive
from tests.step_control.sc_helpers import call, closed_after

_ns = itertools.count()


class ServiceProc:
    """One step_control process, a client session and a feedback recorder."""

    def __init__(self, router, tmp_path, extra: list[str], namespace: str, journal=None):
        self.router = router
        self.ns = namespace
        self.journal = journal or tmp_path / f"{namespace.replace('/', '_')}.journal"
        self.args = ["-m", "services.step_control", "--connect", router.endpoint, "--namespace", namespace,
                     "--journal", str(self.journal), *extra]
        self.client = router.session()
        self.feedback: list[dict] = []
        self.feet: list[dict] = []
        self._subs = [self.client.declare_subscriber(f"{namespace}/step_control/feedback", self._on_fb),
                      self.client.declare_subscriber(f"{namespace}/robot/feet",
                                                     lambda s: self.feet.append(msgpack.unpackb(s.payload.to_bytes())))]
        self.proc = None
        self.start()

    def _on_fb(self, s) -> None:
        self.feedback.append(msgpack.unpackb(s.payload.to_bytes()))

    def start(self) -> None:
        self.proc = spawn(self.args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_alive(self.client, f"{self.ns}/alive/step_control")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            replies = list(self.client.get(f"{self.ns}/step_control/command", payload=msgpack.packb(
                {"command": "status"}), timeout=1.0))
            if replies and replies[0].ok is not None:
                return
            time.sleep(0.05)
        raise TimeoutError("step_control does not answer")

    def key(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}"

    def execute(self, plan, mode: str | None = None):
        req = {"plan": plan.to_dict() if hasattr(plan, "to_dict") else plan}
        if mode:
            req["mode"] = mode
        return call(self.client, self.key("step_control/execute"), req)

    def command(self, command: str):
        return call(self.client, self.key("step_control/command"), {"command": command})

    def status(self) -> dict:
        ok, reply = self.command("status")
        assert ok, reply
        return reply["feedback"]

    def wait(self, predicate, timeout: float = 15.0) -> dict:
        return wait_until(self.status, timeout, "feedback", 0.02, accept=predicate)

    def stop(self) -> None:
        if self.proc is not None:
            stop(self.proc)

    def close(self) -> None:
        self.stop()
        for s in self._subs:
            s.undeclare()
        self.client.close()


@pytest.fixture
def step_control(router, tmp_path):
    def make(*extra: str, journal=None) -> ServiceProc:
        return ServiceProc(router, tmp_path, list(extra), f"sc{next(_ns)}/footstep", journal)
    yield from closed_after(make)


@pytest.fixture
def executors():
    """In-process StepExecutors on a given controller, closed after the test."""
    def make(controller: StepControllerPlugin, params: ExecutorParams, **kw) -> StepExecutor:
        ex = StepExecutor(params, **kw)
        ex.set_controller(controller)
        return ex
    yield from closed_after(make)


@pytest.fixture
def link_factory():
    """In-process navigation links (tests/step_control/test_navigation_loop.InProcessLink), closed after the test."""
    from tests.step_control.test_navigation_loop import InProcessLink
    yield from closed_after(InProcessLink)
