"""A kill -9 of a service during the demo: footstep up reports it and restarts it, and the demo still arrives."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from tests.procs import ROOT, free_port


@pytest.mark.parametrize("victim", ["planner", "step_control", "terrain"])
def test_demo_survives_a_killed_service(victim, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "common.apps.cli", "demo", "--scenario", "mixed", "--speed", "0.5",
                             "--rerun", "off", "--listen", f"tcp/127.0.0.1:{free_port()}", "--namespace", f"kill{victim}",
                             "--state-dir", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: [lines.append(l) for l in proc.stdout], daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not any("walking: walk 1" in l for l in lines):
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.05)
        pids = dict(re.findall(r"(\w+) (\d+)", next(l for l in lines if l.strip().startswith("pids:")).split(":", 1)[1]))
        time.sleep(0.6)
        os.kill(int(pids[victim]), signal.SIGKILL)
        proc.wait(300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    reader.join(5)
    out = "".join(lines)
    assert f"{victim} exited with code -9; restarting" in out, out
    assert "footstep demo: reached the goal" in out, out
    assert proc.returncode == 0
    print(out)
