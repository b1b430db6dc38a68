import subprocess
import sys

from tests.procs import ROOT, free_port, spawn, stop, wait_port


def test_help_lists_the_commands():
    out = subprocess.run([sys.executable, "-m", "common.apps.cli", "--help"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    for cmd in ("router", "service", "up", "demo", "plan", "params", "sim-sensor"):
        assert cmd in out


def test_unknown_command_fails_clearly():
    r = subprocess.run([sys.executable, "-m", "common.apps.cli", "fly"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "unknown command 'fly'" in r.stderr


def test_router_listens_on_loopback_and_stops_on_sigterm():
    port = free_port()
    proc = spawn(["-m", "common.apps.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True)
    try:
        wait_port(port)
        assert proc.stdout.readline().startswith("footstep router")
    finally:
        assert stop(proc) == 0
