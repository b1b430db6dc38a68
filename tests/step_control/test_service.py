"""The step_control service over real Zenoh: continuous walking, Rerun output, the bridge, bad input."""
from __future__ import annotations

import json
import math
import time

import msgpack
import pytest
import zenoh

from common.model.messages import Feet
from common.pluginlib.config import parameter_sets
from tests.step_control.sc_helpers import call, straight_plan

SPEED = ["--param", "simulation/speed_factor=0.08"]  # a 0.63 s step takes 50 ms


def _monotonic(feedback: list[dict]) -> None:
    walks: dict[int, list[dict]] = {}
    for fb in sorted(feedback, key=lambda f: f["seq"]):
        walks.setdefault(fb["walk_id"], []).append(fb)
    for fbs in walks.values():
        for a, b in zip(fbs, fbs[1:]):
            for k in ("last_performed", "currently_executing", "first_changeable"):
                assert b[k] >= a[k], f"{k} went back from {a[k]} to {b[k]} (seq {a['seq']} -> {b['seq']})"


def test_update_halfway_walks_on_to_the_new_goal(step_control, tmp_path):
    rrd = tmp_path / "sc.rrd"
    sc = step_control(*SPEED, "--rerun", "save", str(rrd))
    ok, reply = sc.execute(straight_plan(12, plan_id="first"))
    assert ok and reply["walk_id"] == 1 and not reply["stitched"]
    fb = sc.wait(lambda f: f["last_performed"] >= 5)
    fc = fb["first_changeable"]
    # a replan from the first changeable step, made in a frame that drifted by (0.05, -0.03) m
    leg = "left" if fc % 2 == 0 else "right"
    new = straight_plan(10, first_index=fc, x0=0.25 * fc + 0.05, y0=-0.03, first_leg=leg, plan_id="second")
    ok, reply = sc.execute(new)
    assert ok and reply["stitched"] and reply["pivot"] >= fc, reply
    end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"))
    assert end["state"] == "FINISHED" and not end["stopped"] and end["plan_id"] == "second"
    last = reply["pivot"] + (fc + 9 - reply["pivot"])
    assert end["last_performed"] == fc + 9 == last
    # the robot ends on the new goal, moved onto the queued pivot: a straight line at y = +-0.11
    time.sleep(0.3)
    feet = sc.feet[-1]
    goal_x = 0.25 * (fc + 10)
    moved = feet["left"] if (fc + 9) % 2 == 0 else feet["right"]
    assert moved["pose"]["position"][0] == pytest.approx(goal_x, abs=1e-6)
    assert abs(feet["left"]["pose"]["position"][1] - 0.11) < 1e-6
    assert abs(feet["right"]["pose"]["position"][1] + 0.11) < 1e-6
    states = [f["state"] for f in sorted(sc.feedback, key=lambda f: f["seq"]) if f["walk_id"] == 1]
    first_end = next(i for i, s in enumerate(states) if s != "ACTIVE" and i > states.index("ACTIVE"))
    assert set(states[states.index("ACTIVE"):first_end]) == {"ACTIVE"} and states[first_end] == "FINISHED"
    _monotonic(sc.feedback)
    from common.model.schemas import validate
    for fb in sc.feedback:
        validate("step_control_feedback", fb)
    sc.stop()
    from rerun.chunk import RrdReader

    ents = {c.entity_path for c in RrdReader(str(rrd)).stream().to_chunks()}
    for e in ("/world/robot/steps/queued", "/world/robot/steps/executing", "/world/robot/steps/executed/b0",
              "/world/robot/feet", "/log/step_control", "/metrics/step_control/queue_size"):
        assert e in ents, f"{e} missing from the recording ({sorted(ents)})"


def test_pause_resume_and_stop_over_zenoh(step_control):
    sc = step_control("--param", "simulation/speed_factor=0.15")
    sc.execute(straight_plan(12))
    sc.wait(lambda f: f["last_performed"] >= 1)
    ok, reply = sc.command("pause")
    assert ok and reply["feedback"]["pause_requested"]
    paused = sc.wait(lambda f: f["state"] == "PAUSED")
    time.sleep(0.3)
    assert sc.status()["last_performed"] == paused["last_performed"]
    assert sc.command("resume")[0]
    sc.wait(lambda f: f["state"] == "ACTIVE" and f["last_performed"] > paused["last_performed"])
    assert sc.command("stop")[0]
    end = sc.wait(lambda f: f["state"] == "FINISHED")
    assert end["stopped"] and end["last_performed"] < 11
    _monotonic(sc.feedback)


def test_external_controller_through_the_bridge_after_a_param_set_swap(step_control):
    sc = step_control(*SPEED)
    ns = sc.ns
    # swap to the bridge the way the params service would: a param-set message on the step_control role
    bridge_set = parameter_sets()["step_control_bridge"]
    msg = {"role": "step_control", "parameter_set": bridge_set.to_dict(), "stamp": time.time()}
    sc.client.put(f"{ns}/params/active/step_control", msgpack.packb(msg),
                  encoding=zenoh.Encoding("application/msgpack"))
    sc.wait(lambda f: f["controller"] == "zenoh_bridge_controller", 10)

    # an external walking controller: plain zenoh + msgpack, nothing from this project
    ext = sc.router.session()
    got: list[int] = []

    def on_step(sample):
        m = msgpack.unpackb(sample.payload.to_bytes())
        got.append(m["index"])
        assert m["step"]["foot"]["leg"] in ("left", "right")
        time.sleep(0.02)
        ext.put(f"{ns}/step_control/bridge/done", json.dumps({"index": m["index"], "ok": True}),
                encoding=zenoh.Encoding("application/json"))
    sub = ext.declare_subscriber(f"{ns}/step_control/bridge/step", on_step)
    try:
        ok, reply = sc.execute(straight_plan(6))
        assert ok, reply
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"))
        assert end["state"] == "FINISHED" and end["last_performed"] == 5
        assert got == list(range(6))
        time.sleep(0.3)
        assert sc.feet[-1]["right"]["pose"]["position"][0] == pytest.approx(1.5)
        # a controller that stops answering: the step times out and the walk fails
        sub.undeclare()
        sub = None
        assert sc.execute(straight_plan(2, x0=1.5, start=Feet.from_dict(sc.feet[-1])))[0]
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"), 10)
        assert end["state"] == "FAILED" and end["error_code"] == "TIMEOUT"
    finally:
        if sub is not None:
            sub.undeclare()
        ext.close()


def _err(reply: dict) -> dict:
    assert "error" in reply, reply
    return reply["error"]


def test_bad_input_on_every_queryable(step_control):
    sc = step_control("--param", "simulation/speed_factor=0.15")
    exe, cmd = sc.key("step_control/execute"), sc.key("step_control/command")
    good = straight_plan(4).to_dict()
    nan_plan = straight_plan(4).to_dict()
    nan_plan["steps"][1]["foot"]["pose"]["position"][0] = math.nan
    cases = [
        (exe, None, b"\xc1\xc1 not msgpack", "application/msgpack", "malformed"),
        (exe, None, b"{not json", "application/json", "malformed"),
        (exe, {"plan": {"steps": "many"}}, None, None, "/plan/steps"),
        (exe, {"plan": {"steps": [{"index": "zero", "foot": good["steps"][0]["foot"]}]}}, None, None, "/plan/steps/0/index"),
        (exe, {}, None, None, "plan"),
        (exe, {"plan": {"steps": [{"index": 0}]}}, None, None, "foot"),
        (exe, {"plan": nan_plan}, None, None, "/plan/steps/1/foot/pose/position/0"),
        (exe, None, b'{"plan": {"steps": [{"index": 0, "foot": {"leg": "left", "pose": {"position": [NaN, 0, 0]}}}]}}',
         "application/json", "non-finite"),
        (exe, {"plan": good, "mode": "sideways"}, None, None, "/mode"),
        (cmd, None, b"\xc1", "application/msgpack", "malformed"),
        (cmd, {"command": 3}, None, None, "/command"),
        (cmd, {}, None, None, "command"),
        (cmd, {"command": "jump"}, None, None, "/command"),
    ]
    for key, req, raw, enc, needle in cases:
        ok, reply = call(sc.client, key, req, raw=raw, encoding=enc or "application/msgpack")
        assert not ok, (key, req, raw, reply)
        err = _err(reply)
        assert err["code"] == "INVALID_REQUEST" and needle in err["message"] + " " + str(err.get("path")), (needle, err)
        assert sc.status()["state"] == "READY"
    # refused plans while walking: the walk and its queue stay as they were
    assert sc.execute(straight_plan(10))[0]
    assert sc.command("pause")[0]
    before = sc.wait(lambda f: f["state"] == "PAUSED")
    fc = before["first_changeable"]
    wrong = straight_plan(4, first_index=fc, first_leg="right" if fc % 2 == 0 else "left")
    gap = straight_plan(5, first_index=fc, first_leg="left" if fc % 2 == 0 else "right").to_dict()
    del gap["steps"][2]
    for plan, needle, code in ((wrong, f"wrong foot at the pivot step {fc}", "INCONSISTENT_STEP_PLAN"),
                               (gap, "gap in its step indices", "INCONSISTENT_STEP_PLAN"),
                               (straight_plan(3), "a walk is PAUSED", "BUSY")):
        ok, reply = sc.execute(plan, mode="new" if code == "BUSY" else None)
        assert not ok and _err(reply)["code"] == code and needle in _err(reply)["message"], reply
        now = sc.status()
        for k in ("state", "queue_size", "queue_first", "queue_last", "first_changeable", "last_performed"):
            assert now[k] == before[k], k
    ok, reply = sc.command("resume")
    assert ok and sc.wait(lambda f: f["state"] == "FINISHED")["last_performed"] == 9
    assert sc.proc.poll() is None


def test_param_set_swap_waits_for_the_walk_to_end(step_control):
    sc = step_control("--param", "simulation/speed_factor=0.1")
    assert sc.execute(straight_plan(10))[0]
    sc.wait(lambda f: f["last_performed"] >= 1)
    msg = {"role": "step_control", "parameter_set": parameter_sets()["step_control_bridge"].to_dict()}
    sc.client.put(f"{sc.ns}/params/active/step_control", msgpack.packb(msg))
    time.sleep(0.2)
    assert sc.status()["controller"] == "simulated_walking_controller"
    end = sc.wait(lambda f: f["state"] == "FINISHED")
    assert end["last_performed"] == 9
    sc.wait(lambda f: f["controller"] == "zenoh_bridge_controller", 5)
