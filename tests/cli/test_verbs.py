"""Every operator verb of ``footstep`` against live services: status, plan, walk, pause, resume, stop, cancel."""
from __future__ import annotations

import json
import math
import signal
import time
from importlib.metadata import version

import pytest

from common.model.messages import Pose
from tests.cli.conftest import SERVICES
from tests.procs import stop as stop_proc

PLAN = ("--plan-mode", "2d", "--time", "2")  # generous: the machine is shared, and 2d plans end early anyway


def idle(fb: dict) -> bool:
    return fb["state"] in ("READY", "FINISHED", "FAILED")


def test_status_says_who_runs_what(stack):
    code, st = stack.cli_json("status")
    for _ in range(5):  # on a loaded machine a service just up may answer after the CLI's 2 s: it says so, as None
        if st.get("terrain") is not None and st.get("planner") is not None:
            break
        time.sleep(1.0)
        code, st = stack.cli_json("status")
    assert code == 0, st
    for name in SERVICES:
        s = st["services"][name]
        assert s["alive"] and s["version"] == version("footstep-planning") and s["pid"] > 0, (name, s)
    assert st["active"]["planner"]["name"] == "default" and st["active"]["planner"]["revision"] >= 0
    assert st["services"]["planner"]["runs"]["name"] == "default"
    assert isinstance(st["terrain"]["version"], int)
    assert st["walk"]["state"] in ("READY", "FINISHED")
    human = stack.cli("status")
    assert human.returncode == 0 and "step_control" in human.stdout and "walk" in human.stdout


def test_plan_reads_degrees_warns_on_radians_and_honours_separation(stack):
    code, out = stack.cli_json("plan", "--goal", "1", "0.5", "90", "--yaw-deg", "--start", "0", "0", "0", *PLAN)
    assert code == 0, out
    last = Pose.from_dict(out["plan"]["steps"][-1]["foot"]["pose"])
    assert last.yaw == pytest.approx(math.pi / 2, abs=0.2)
    r = stack.cli("plan", "--goal", "1", "0", "90", "--start", "0", "0", "0", *PLAN)
    assert "did you mean 90 degrees (--yaw-deg)?" in r.stderr
    code, out = stack.cli_json("plan", "--goal", "1.2", "0", "0", "--separation", "0.32", *PLAN)  # no --start
    assert code == 0, out
    ends = {s["foot"]["leg"]: Pose.from_dict(s["foot"]["pose"]) for s in out["plan"]["steps"][-2:]}
    assert abs(ends["left"].y - ends["right"].y) == pytest.approx(0.32, abs=0.03)


def test_progress_numbers_are_rounded(capsys):
    from common.apps.plan_cli import Progress
    Progress("r1")({"expansions": 1520, "epsilon": 4.000000001, "best_cost": 6.7243667450461055})
    line = capsys.readouterr().err
    assert "best cost 6.724 " in line and "eps 4.00 " in line and "6.72436" not in line


def test_walk_to_a_goal_follows_it_to_finished(stack):
    stack.wait_walk(idle)
    code, out = stack.cli_json("walk", "--goal", *stack.ahead(0.8), *PLAN)
    assert code == 0, out
    assert out["state"] == "FINISHED" and not out["stopped"] and out["steps"] >= 2
    assert out["last_performed"] == stack.walk_state()["last_performed"]
    code, st = stack.cli_json("status")  # where the feet landed is part of the status after a walk
    assert code == 0 and st["walk"]["landed_poses"] == "reported", st["walk"]
    assert st["walk"]["last_landing"]["index"] == out["last_performed"] and st["walk"]["hold"] is None
    assert "landed poses reported; step" in stack.cli("status").stdout


def test_walk_via_a_waypoint_passes_it_and_reports_it_done(stack):
    stack.wait_walk(idle)
    gx, gy, gyaw = stack.ahead(1.2)
    via = f"{float(gx) - 0.6:.3f},{float(gy) + 0.2:.3f}"
    code, out = stack.cli_json("walk", "--via", via, "--goal", gx, gy, gyaw, *PLAN)
    assert code == 0, out
    assert out["navigation"]["reached"] and out["navigation"]["waypoints"] == {"done": [0], "remaining": [],
                                                                              "missed": []}, out


def test_walk_a_saved_plan(stack, tmp_path):
    stack.wait_walk(idle)
    r = stack.cli("plan", "--goal", *stack.ahead(0.5), *PLAN, "--json")
    assert r.returncode == 0, r.stderr
    path = tmp_path / "plan.json"
    path.write_text(r.stdout)
    walk = stack.cli("walk", str(path))
    assert walk.returncode == 0, walk.stderr
    assert "FINISHED" in walk.stdout


def test_pause_resume_and_stop_mid_walk(stack):
    stack.wait_walk(idle)
    walk = stack.start_cli("walk", "--goal", *stack.ahead(5.0), *PLAN, "--json")  # long: a CLI takes a second
    try:
        stack.wait_walk(lambda fb: fb["state"] == "ACTIVE" and fb["last_performed"] >= 1)
        code, out = stack.cli_json("pause")
        assert code == 0 and out["accepted"], out
        paused = stack.wait_walk(lambda fb: fb["state"] == "PAUSED")
        time.sleep(0.5)
        assert stack.walk_state()["last_performed"] == paused["last_performed"]  # it holds
        code, st = stack.cli_json("status")
        assert st["walk"]["state"] == "PAUSED"
        code, out = stack.cli_json("resume")
        assert code == 0 and out["state"] == "ACTIVE", out
        stack.wait_walk(lambda fb: fb["last_performed"] > paused["last_performed"])
        code, out = stack.cli_json("stop")
        assert code == 0 and out["accepted"], out
        assert walk.wait(30) == 3, walk.stdout.read()[-3000:]  # the walk ended because it was stopped
        result = json.loads(walk.stdout.read())
        assert result["state"] == "FINISHED" and result["stopped"]
        assert result["last_performed"] < result["steps"] - 1
    finally:
        stop_proc(walk)


def test_ctrl_c_stops_a_walk_without_a_terminal(stack):
    stack.wait_walk(idle)
    walk = stack.start_cli("walk", "--goal", *stack.ahead(3.0), *PLAN)
    try:
        stack.wait_walk(lambda fb: fb["state"] == "ACTIVE" and fb["last_performed"] >= 0)
        walk.send_signal(signal.SIGINT)
        assert walk.wait(10) == 130
        fb = stack.wait_walk(idle)
        assert fb["state"] == "FINISHED" and fb["stopped"]
    finally:
        stop_proc(walk)


def test_emergency_stop(stack):
    stack.wait_walk(idle)
    walk = stack.start_cli("walk", "--goal", *stack.ahead(3.0), *PLAN, "--json")
    try:
        stack.wait_walk(lambda fb: fb["state"] == "ACTIVE")
        code, out = stack.cli_json("stop", "--emergency")
        assert code == 0 and out["state"] == "FAILED", out
        assert walk.wait(20) == 1
        assert json.loads(walk.stdout.read())["error_code"] == "CANCELLED"
    finally:
        stop_proc(walk)


def test_cancel_a_running_plan_and_json_errors(stack):
    planning = stack.start_cli("plan", "--goal", "9", "6", "3", "--plan-mode", "2d", "--time", "30", "--json")
    try:
        from common.runtime.client import FootstepClient
        client = FootstepClient(stack.session, "clitest")
        deadline = time.monotonic() + 20
        rid = None
        while rid is None and time.monotonic() < deadline:
            rid = client.request("planner/status")["running"]
            time.sleep(0.05)
        assert rid, f"the plan request never ran: {planning.poll()} {planning.stdout.read() if planning.poll() is not None else ''}"
        code, out = stack.cli_json("cancel", rid)
        assert code == 0 and out["cancelled"], out
        assert planning.wait(20) == 1
        assert json.loads(planning.stdout.read())["error"]["code"] == "CANCELLED"
    finally:
        stop_proc(planning)
    code, out = stack.cli_json("cancel", "no-such-request")
    assert code == 1 and out["error"]["code"] == "NOT_FOUND"
    code, out = stack.cli_json("resume")  # nothing to resume: the service's refusal, as JSON
    assert code == 1 and out["error"]["code"] == "INVALID_REQUEST"


def test_status_shows_the_terrain_version_and_age_after_a_scan(stack):
    import numpy as np

    from common.model import codec
    code, before = stack.cli_json("status")
    assert code == 0, before
    xs, ys = np.meshgrid(np.linspace(0.2, 1.5, 40), np.linspace(-0.5, 0.5, 30))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype(np.float32)
    pub = stack.session.declare_publisher("clitest/terrain/points")
    deadline = time.monotonic() + 10
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.05)
    pub.put(codec.encode({"points": pts, "origin": [0.0, 0.0, 1.5], "stamp": time.time()}))
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        code, st = stack.cli_json("status")
        if st["terrain"]["version"] > (before["terrain"]["version"] or 0):
            break
        time.sleep(0.2)
    assert st["terrain"]["version"] > (before["terrain"]["version"] or 0)
    assert 0 <= st["terrain"]["age"] < 20 and st["terrain"]["known_cells"] > 0
    assert "updated" in stack.cli("status").stdout


def test_ctrl_c_on_a_terminal_asks_pause_then_stop(stack):
    import os
    import pty
    import subprocess
    import sys

    from tests.procs import ROOT
    stack.wait_walk(idle)
    master, slave = pty.openpty()
    walk = subprocess.Popen([sys.executable, "-m", "common.apps.cli", "walk", "--goal", *stack.ahead(3.0), *PLAN,
                             "--connect", stack.endpoint, "--namespace", "clitest"], cwd=ROOT, stdin=slave,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    os.close(slave)
    try:
        stack.wait_walk(lambda fb: fb["state"] == "ACTIVE" and fb["last_performed"] >= 0)
        walk.send_signal(signal.SIGINT)
        os.write(master, b"p\n")
        paused = stack.wait_walk(lambda fb: fb["state"] == "PAUSED")
        assert walk.poll() is None  # still following the paused walk
        walk.send_signal(signal.SIGINT)
        os.write(master, b"s\n")
        rc = walk.wait(20)
        err = walk.stderr.read()
        assert rc == 3, err[-3000:]
        assert "walk interrupted: [p]ause, [s]top" in err and "[r]esume" in err
        fb = stack.walk_state()
        assert fb["stopped"] and fb["last_performed"] == paused["last_performed"]
    finally:
        os.close(master)
        stop_proc(walk)


def test_a_bad_rerun_sink_is_a_clear_error_before_anything_starts():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "common.apps.cli", "demo", "--rerun", "none"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    assert "--rerun must be 'off', 'save FILE', 'connect URL' or 'spawn', got 'none'" in out.stderr
    assert "Traceback" not in out.stderr
