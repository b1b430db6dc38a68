"""Helpers for tests that run real processes on loopback: free ports, a router, service subprocesses."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

import zenoh

from common.runtime.router import free_port, wait_port
from common.runtime.zenoh_session import open_session, session_options

ROOT = Path(__file__).resolve().parent.parent

# Every test process keeps its state under one throw-away directory, never in the checkout's ./var or a
# developer's own FOOTSTEP_STATE_DIR. Caches are not state: the step tables come from the real shared cache
# (FOOTSTEP_CACHE_DIR, else the user cache dir, built by setup's `python -m services.planner.precompile`), so the
# suite never builds them.
STATE_ROOT = tempfile.mkdtemp(prefix="footstep-test-state-")
os.environ["FOOTSTEP_STATE_DIR"] = STATE_ROOT

_STATEFUL = {"services.terrain": "terrain", "services.params": "params", "services.step_control": "step_control"}


def _own_state(args: list[str]) -> list[str]:
    """``args`` plus a fresh state directory (or journal) for a stateful service that was not given one.

    A terrain map, a parameter store or a walk journal left by one test must never be picked up by the next.
    """
    service = None
    if len(args) >= 2 and args[0] == "-m":
        service = _STATEFUL.get(args[1])
        if args[1] == "common.apps.cli" and len(args) >= 4 and args[2] == "service":
            service = args[3] if args[3] in _STATEFUL.values() else None
    if service is None:
        return args
    fresh = tempfile.mkdtemp(prefix=f"{service}-", dir=STATE_ROOT)
    if service == "step_control":
        return args if "--journal" in args else [*args, "--journal", str(Path(fresh) / "walk.journal")]
    return args if "--state-dir" in args or "--map-file" in args else [*args, "--state-dir", fresh]


def spawn(args: list[str], env: dict[str, str] | None = None, **kwargs) -> subprocess.Popen:
    """Start ``python ARGS`` from the repository root, in its own process group."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.setdefault("PYTHONUNBUFFERED", "1")
    if env:
        e.update(env)
    return subprocess.Popen([sys.executable, *_own_state(list(args))], cwd=ROOT, env=e, start_new_session=True,
                            **kwargs)


def stop(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGTERM the process we started, then SIGKILL if it does not exit."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode


class Router:
    """A router subprocess on a free loopback port."""

    def __init__(self) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = spawn(["-m", "common.runtime.router", "--listen", self.endpoint], stdout=subprocess.DEVNULL)
        wait_port(self.port)

    def session(self, mode: str = "client", namespace: str = "footstep") -> zenoh.Session:
        return open_session(session_options(connect=self.endpoint, mode=mode, namespace=namespace))

    def stop(self) -> None:
        stop(self.proc)


def stop_stack(session: zenoh.Session, procs: Iterable[subprocess.Popen], router: Router) -> None:
    """Tear a service stack down in the order that lets each part go cleanly: the client session, the services,
    then the router they connect through."""
    session.close()
    for proc in procs:
        stop(proc)
    router.stop()


def wait_alive(session: zenoh.Session, key: str, timeout: float = 20.0) -> None:
    """Wait until a liveliness token ``key`` is up (a service has finished starting)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(key, timeout=0.5)):
            return
        time.sleep(0.1)
    raise TimeoutError(f"liveliness token {key} not up after {timeout} s")
