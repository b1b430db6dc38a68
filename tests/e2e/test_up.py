"""``footstep up``: everything comes up, a killed service is reported and restarted, SIGTERM stops all."""
import os
import re
import signal
import subprocess
import threading
import time

from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from tests.procs import free_port, spawn, stop


def test_up_restarts_a_killed_service_and_stops_everything(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    proc = spawn(["-m", "common.apps.cli", "up", "--listen", ep, "--namespace", "uptest", "--state-dir", str(tmp_path),
                  "--log-dir", str(tmp_path / "logs")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(l) for l in proc.stdout], daemon=True).start()
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any("Ctrl-C" in l for l in lines):
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.2)
        text = "".join(lines)
        assert "up: params, terrain, planner, step_control" in text, text
        pids = {m.group(1): int(m.group(2)) for m in re.finditer(r"(\w+) pid (\d+)", text)}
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
    for name, pid in pids.items():
        try:
            os.kill(pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        assert not alive, f"{name} (pid {pid}) outlived footstep up"
