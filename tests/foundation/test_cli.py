import json
import signal
import subprocess
import sys
import time

from tests.procs import ROOT, free_port, spawn, stop, wait_port


def footstep(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "common.apps.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_the_commands():
    out = footstep("--help").stdout
    for cmd in ("router", "service", "up", "demo", "plan", "params", "sim-sensor", "walk", "pause", "resume", "stop",
                "cancel", "status"):
        assert cmd in out


def test_version_comes_from_the_package_metadata():
    from importlib.metadata import version
    assert footstep("--version").stdout.strip() == f"footstep {version('footstep-planning')}"


def test_unknown_command_fails_clearly_with_a_suggestion():
    r = footstep("stauts")
    assert r.returncode == 2 and "No such command 'stauts'" in r.stderr and "Did you mean 'status'" in r.stderr
    r = footstep("fly", "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["error"]["code"] == "INVALID_REQUEST"


def test_client_commands_give_up_on_a_missing_router_and_say_so():
    ep = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    r = footstep("status", "--connect", ep, "--timeout", "1.5", "--json")
    took = time.monotonic() - t0
    err = json.loads(r.stdout)["error"]
    assert r.returncode == 1 and err["code"] == "TIMEOUT" and ep in err["message"], r
    assert f"waiting for the router at {ep}" in r.stderr
    assert took < 15  # bounded by the timeout, not by zenoh (which would wait forever)
    r = footstep("params", "list", "--connect", ep, "--timeout", "1")
    assert r.returncode == 1 and "no router at" in r.stderr


def test_ctrl_c_ends_a_waiting_client_at_once_with_130():
    ep = f"tcp/127.0.0.1:{free_port()}"
    for args in (["plan", "--goal", "1", "0", "0"], ["params", "list"]):
        p = spawn(["-m", "common.apps.cli", *args, "--connect", ep, "--timeout", "60"], stderr=subprocess.PIPE,
                  text=True)
        try:
            assert "waiting for the router" in p.stderr.readline()
            p.send_signal(signal.SIGINT)
            assert p.wait(5) == 130
        finally:
            stop(p)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_ctrl_c_works_in_processes_started_with_sigint_ignored():
    """A shell script's ``footstep ... &`` starts with SIGINT ignored: Ctrl-C still ends a client and a service."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    for args, want in ((["-m", "common.apps.cli", "params", "list", "--connect", ep, "--timeout", "60"], 130),
                       (["-m", "services.params", "--connect", ep, "--namespace", "sigign"], None)):
        p = spawn(args, stderr=subprocess.PIPE, text=True, preexec_fn=_ignore_sigint)
        try:
            assert "waiting for the router" in p.stderr.readline()
            p.send_signal(signal.SIGINT)
            rc = p.wait(5)  # ended by the Ctrl-C (a service's exit code is its own)
            assert want is None or rc == want, (args, rc)
        finally:
            stop(p)


def test_router_listens_on_loopback_and_stops_on_sigterm():
    port = free_port()
    proc = spawn(["-m", "common.apps.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True)
    try:
        wait_port(port)
        assert proc.stdout.readline().startswith("footstep router")
    finally:
        assert stop(proc) == 0


def test_a_service_waits_for_its_router_and_ctrl_c_reaches_it():
    from common.runtime.zenoh_session import open_session, session_options
    from tests.procs import wait_alive
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    waiting = spawn(["-m", "services.params", "--connect", ep, "--namespace", "waittest"], stderr=subprocess.PIPE,
                    text=True)
    interrupted = spawn(["-m", "services.params", "--connect", ep, "--namespace", "waittest2"],
                        stderr=subprocess.PIPE, text=True)
    router = None
    try:
        assert "waiting for the router" in waiting.stderr.readline()
        assert "waiting for the router" in interrupted.stderr.readline()
        interrupted.send_signal(signal.SIGINT)
        interrupted.wait(5)  # ended by Ctrl-C although no router ever came
        router = spawn(["-m", "common.runtime.router", "--listen", ep], stdout=subprocess.DEVNULL)
        wait_port(port)
        s = open_session(session_options(connect=ep))
        try:
            wait_alive(s, "waittest/alive/params", timeout=30)  # it connected once the router came
        finally:
            s.close()
    finally:
        stop(waiting)
        stop(interrupted)
        if router is not None:
            stop(router)
