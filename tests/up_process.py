"""``footstep up`` as a test's subprocess: started with its output collected, waited until every service runs,
and checked to leave no service behind once stopped."""
from __future__ import annotations

import os
import re
import subprocess
import threading
import time

from tests.procs import spawn


def start_up(*flags: str) -> tuple[subprocess.Popen, list[str]]:
    """``footstep up FLAGS`` in its own process group, and the list its output lines are appended to as they come."""
    proc = spawn(["-m", "common.apps.cli", "up", *flags], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line) for line in proc.stdout], daemon=True).start()
    return proc, lines


def wait_running(proc: subprocess.Popen, lines: list[str], timeout: float) -> str:
    """Until ``up`` prints its Ctrl-C hint (all it started is up), at most ``timeout`` s; its output so far.
    AssertionError, with that output, when it exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not any("Ctrl-C" in line for line in lines):
        assert proc.poll() is None, "".join(lines)
        time.sleep(0.2)
    return "".join(lines)


def started_pids(text: str) -> dict[str, int]:
    """The pid of each process ``up`` reported starting (``NAME pid N``) in its output ``text``."""
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"(\w+) pid (\d+)", text)}


def assert_none_outlived(pids: dict[str, int]) -> None:
    """No process of ``pids`` still runs (after ``up`` was stopped)."""
    for name, pid in pids.items():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        raise AssertionError(f"{name} (pid {pid}) outlived footstep up")
