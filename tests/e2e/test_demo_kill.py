"""A kill -9 of the planner, step control and terrain at once during the demo: the launcher reports and restarts
each, and the demo still arrives (one demo for the three: each victim's recovery is the same behaviour)."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

from tests.procs import ROOT, free_port

VICTIMS = ("planner", "step_control", "terrain")


def test_demo_survives_killed_services(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "common.apps.cli", "demo", "--scenario", "mixed", "--speed", "0.5",
                             "--rerun", "off", "--listen", f"tcp/127.0.0.1:{free_port()}", "--namespace", "killed",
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
        for victim in VICTIMS:
            os.kill(int(pids[victim]), signal.SIGKILL)
        proc.wait(300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    reader.join(5)
    out = "".join(lines)
    for victim in VICTIMS:
        assert f"{victim} exited with code -9; restarting" in out, out
    assert "footstep demo: reached the goal" in out, out
    assert proc.returncode == 0
    print(out)
