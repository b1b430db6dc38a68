"""The launcher: restarts back off exponentially, a crash loop names its last error, and nothing outlives it."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from common.apps.launcher import Child, Launcher, last_error_line
from tests.procs import free_port, spawn, stop

pytestmark = pytest.mark.timeout(150)

CRASH = "import sys; print('starting', flush=True); print('ValueError: bad robot config', flush=True); sys.exit(3)"


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.startswith("State:") and "Z" in line for line in f)
    except FileNotFoundError:
        return True


def test_last_error_line_is_the_exception_line():
    lines = ["INFO up", "Traceback (most recent call last):", '  File "x.py", line 1', "KeyError: 'foot'", ""]
    assert last_error_line(lines) == "KeyError: 'foot'"
    assert last_error_line(["all fine"]) is None


def _restarts(la: Launcher, name: str, code: str, starts: int) -> Child:
    """Run ``python -c CODE`` under the launcher until it was started ``starts`` times (12 s at most), then stop
    the launcher; the child, with its start times."""
    try:
        child = la.add(name, ["-c", code])
        la.watch()
        deadline = time.monotonic() + 12
        while len(child.spawned_at) < starts and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        la.stop()
    return child


def test_crash_loop_backs_off_and_names_the_last_error():
    said: list[tuple[float, str]] = []
    la = Launcher("bo", "tcp/127.0.0.1:1", say=lambda m: said.append((time.monotonic(), m)))
    child = _restarts(la, "crasher", CRASH, 6)
    starts = child.spawned_at
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    print("spawn times:", [round(t - starts[0], 2) for t in starts], "gaps:", [round(g, 2) for g in gaps])
    assert len(starts) >= 5, said
    delays = [float(m.group(1)) for _, text in said for m in [re.search(r"restarting it in ([\d.]+) s", text)] if m]
    assert delays[:4] == [0.0, 0.5, 1.0, 2.0], said
    for gap, delay in zip(gaps, delays):
        assert gap >= delay, (gaps, delays)
    loop = [text for _, text in said if "crash-looping" in text]
    assert loop and "ValueError: bad robot config" in loop[0], said


def test_backoff_resets_after_a_healthy_run():
    said: list[str] = []
    la = Launcher("bo2", "tcp/127.0.0.1:1", say=said.append)
    la.healthy_after = 0.5
    _restarts(la, "flaky", "import time, sys; time.sleep(0.8); sys.exit(1)", 4)
    delays = [float(m.group(1)) for text in said for m in [re.search(r"restarting it in ([\d.]+) s", text)] if m]
    assert len(delays) >= 3 and set(delays) == {0.0}, said
    assert not any("crash-looping" in t for t in said)


def test_children_die_with_a_killed_launcher():
    script = ("import time; from common.apps.launcher import Launcher; la = Launcher('pd', 'tcp/127.0.0.1:1'); "
              "c = la.add('sleeper', ['-c', 'import time; time.sleep(120)']); print(c.proc.pid, flush=True); "
              "time.sleep(120)")
    proc = spawn(["-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(proc.stdout.readline())
        assert not gone(pid)
        proc.kill()
        proc.wait(5)
        deadline = time.monotonic() + 5
        while not gone(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert gone(pid), "a child outlived the launcher killed by SIGKILL"
    finally:
        stop(proc)


def _pids(text: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"(\w+) (?:pid )?(\d{2,})", text)}


@pytest.mark.parametrize("command,sig,ready", [
    ("demo", signal.SIGTERM, "pids:"),
    ("up", signal.SIGHUP, "Ctrl-C stops everything"),
])
def test_signal_stops_everything_it_started(tmp_path, command, sig, ready):
    ep = f"tcp/127.0.0.1:{free_port()}"
    argv = ["-m", "common.apps.cli", command, "--listen", ep, "--namespace", f"sig{command}", "--state-dir",
            str(tmp_path), "--rerun", "off"]
    proc = spawn(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(ln) for ln in proc.stdout], daemon=True).start()
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any(ready in ln for ln in lines):
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.2)
        line = "".join(lines)
        pids = {n: p for n, p in _pids(line).items() if n in ("router", "params", "terrain", "planner",
                                                              "step_control")}
        assert len(pids) == 5, line
        if command == "demo":  # let it start the simulated sensor too
            time.sleep(1.0)
        proc.send_signal(sig)
        rc = proc.wait(40)
    finally:
        stop(proc, timeout=30)
    assert rc == (0 if command == "up" else 128 + sig), "".join(lines)
    left = [n for n, p in pids.items() if not gone(p)]
    assert not left, f"{left} outlived footstep {command} after {sig.name}"
    assert sys.platform != "linux" or not _sensor_alive(tmp_path)


def _sensor_alive(state) -> bool:
    """Any process still running the simulated sensor for this test's state directory's namespace."""
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = open(f"/proc/{d}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            if b"services.terrain.sim_sensor" in cmd and b"sigdemo" in cmd and not gone(int(d)):
                return True
    return False
