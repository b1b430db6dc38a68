"""``footstep up``: everything comes up, a killed service is reported and restarted, SIGTERM stops all."""
import os
import signal
import time

from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from tests.procs import free_port, stop
from tests.up_process import assert_none_outlived, start_up, started_pids, wait_running


def test_up_restarts_a_killed_service_and_stops_everything(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    proc, lines = start_up("--listen", ep, "--namespace", "uptest", "--state-dir", str(tmp_path),
                           "--log-dir", str(tmp_path / "logs"))
    try:
        text = wait_running(proc, lines, 90)
        assert "up: params, terrain, planner, step_control" in text, text
        pids = started_pids(text)
        assert set(pids) >= {"router", "params", "terrain", "planner", "step_control"}, text

        os.kill(pids["planner"], signal.SIGKILL)
        session = open_session(session_options(connect=ep, mode="client", namespace="uptest"))
        client = FootstepClient(session, "uptest")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any("planner exited" in l for l in lines):
            time.sleep(0.1)
        assert any("planner exited with code -9; restarting" in l for l in lines), "".join(lines)
        assert client.wait_for(["params", "terrain", "planner", "step_control"], timeout=60) == []
        assert client.request("planner/status")["parameter_set"] == "default"
        session.close()
    finally:
        rc = stop(proc, timeout=30)
    assert rc == 0
    assert_none_outlived(pids)
