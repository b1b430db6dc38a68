"""``footstep up --secure DIR``: the router speaks TLS only and each service runs under its own certificate."""
from __future__ import annotations

import pytest
import zenoh

from common.model.errors import ServiceError
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import SessionOptions, open_session
from common.security import certs, zenoh_configs
from tests.procs import free_port, stop
from tests.security.conftest import raw_client
from tests.up_process import start_up, wait_running


def test_up_secure_runs_every_service_under_its_identity(tmp_path):
    d = tmp_path / "certs"
    certs.init(d)
    zenoh_configs.write_all(d, d.resolve())
    ep = f"tls/127.0.0.1:{free_port()}"
    proc, lines = start_up("--secure", str(d), "--listen", ep, "--namespace", "footstep",
                           "--state-dir", str(tmp_path / "state"))
    sessions = []
    try:
        text = wait_running(proc, lines, 90)
        assert "up: params, terrain, planner, step_control" in text, text

        with pytest.raises(zenoh.ZError):  # the loopback default (plain TCP, no certificate) is not let in
            raw_client(ep.replace("tls/", "tcp/"), None)
        for identity in ("operator", "viewer"):
            sessions.append(open_session(SessionOptions(connect=[ep], zenoh_config=str(d / f"{identity}.json5"))))
        op, viewer = (FootstepClient(s, "footstep") for s in sessions)
        assert op.request("planner/status")["parameter_set"] == "default"
        assert viewer.request("step_control/status")["state"] == "READY"
        with pytest.raises(ServiceError, match="nobody answers"):
            viewer.request("params/activate", {"role": "planner", "name": "default"}, timeout=3)
        assert op.request("params/activate", {"role": "planner", "name": "default"})["role"] == "planner"
    finally:
        for s in sessions:
            s.close()
        rc = stop(proc, timeout=30)
    assert rc == 0
