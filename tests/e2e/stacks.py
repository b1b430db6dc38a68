"""The whole system for an end-to-end test: router and four services from the launcher, a client session, the
simulated controller's speed, and optionally the sim sensor on a scenario."""
from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from common.apps.launcher import Launcher
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from tests.procs import STATE_ROOT


@contextmanager
def launched(ns: str, speed: float, scenario: str | None = None) -> Iterator[tuple[Launcher, zenoh.Session]]:
    """(launcher, session) with the services of namespace ``ns`` up, step control's simulated walk at ``speed``
    and, given ``scenario``, the sim sensor scanning it at 5 Hz; everything stopped on exit."""
    state = tempfile.mkdtemp(prefix=f"{ns}-", dir=STATE_ROOT)
    launcher = Launcher(ns, None, "off", state, f"{state}/logs")
    launcher.start()
    session = None
    try:
        missing = launcher.wait_ready(120.0)
        assert not missing, f"services not up: {missing} (logs in {state}/logs)"
        session = open_session(session_options(connect=launcher.endpoint, mode="client", namespace=ns))
        client = FootstepClient(session, ns)
        cur = client.request("params/sets/step_control")
        client.request("params/update", {"name": "step_control", "revision": cur["revision"], "merge": True,
                                         "params": {"simulation": {"speed_factor": speed}}})
        if scenario is not None:
            launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", scenario, "--rate", "5",
                                        *launcher.common_flags()])
        yield launcher, session
    finally:
        if session is not None:
            session.close()
        launcher.stop()
