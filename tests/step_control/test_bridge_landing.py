"""The Zenoh bridge's done message with the landed foot, over real Zenoh: robot/feet and the feedback show the actual
pose, a malformed foot is dropped and counted, and a done message without one keeps today's planned feet."""
from __future__ import annotations

import json
import time

import msgpack
import pytest
import zenoh

from common.pluginlib.config import parameter_sets
from services.step_control.landings import PLANNED_ONLY, REPORTED
from tests.step_control.sc_helpers import straight_plan


def to_bridge(sc) -> None:
    """Swap step control to the shipped bridge set the way the params service would."""
    bridge_set = parameter_sets()["step_control_bridge"]
    msg = {"role": "step_control", "parameter_set": bridge_set.to_dict(), "stamp": time.time()}
    sc.client.put(f"{sc.ns}/params/active/step_control", msgpack.packb(msg),
                  encoding=zenoh.Encoding("application/msgpack"))
    sc.wait(lambda f: f["controller"] == "zenoh_bridge_controller", 10)


class Controller:
    """An outside walking controller: plain zenoh + msgpack; ``land(step)`` says what its done message holds."""

    def __init__(self, sc, land):
        self.sc = sc
        self.land = land
        self.session = sc.router.session()
        self.sub = self.session.declare_subscriber(f"{sc.ns}/step_control/bridge/step", self._on_step)

    def _on_step(self, sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        done = {"index": m["index"], "ok": True, **self.land(m["step"])}
        self.session.put(f"{self.sc.ns}/step_control/bridge/done", json.dumps(done),
                         encoding=zenoh.Encoding("application/json"))

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _left_by(step: dict, dy: float) -> dict:
    foot = json.loads(json.dumps(step["foot"]))
    foot["pose"]["position"][1] += dy
    return {"foot": foot}


def test_bridge_done_with_the_landed_foot(step_control):
    sc = step_control()
    to_bridge(sc)

    def land(step):
        if step["index"] == 2:
            return {"foot": {"leg": step["foot"]["leg"], "pose": {"position": [0.0, "x", 0.0]}}}
        if step["index"] == 3:
            other = "left" if step["foot"]["leg"] == "right" else "right"
            return {"foot": dict(_left_by(step, 0.02)["foot"], leg=other)}
        return _left_by(step, 0.02)
    ctrl = Controller(sc, land)
    try:
        ok, reply = sc.execute(straight_plan(6))
        assert ok, reply
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"))
        assert end["state"] == "FINISHED" and end["last_performed"] == 5
        assert end["landed_poses"] == REPORTED
        errors = {r["index"]: r["error"]["position_m"] for r in end["landings"]}
        assert errors[0] == pytest.approx(0.02) and errors[5] == pytest.approx(0.02)
        assert errors[2] == 0.0 and errors[3] == 0.0  # the malformed feet were dropped: landed as planned
        time.sleep(0.3)
        feet = sc.feet[-1]
        assert feet["right"]["pose"]["position"][1] == pytest.approx(-0.11 + 0.02)
        assert feet["left"]["pose"]["position"][1] == pytest.approx(0.11 + 0.02)
        ok, status = sc.command("status")
        assert ok and status["controller"]["faults"] == {"malformed_foot": 2}, status["controller"]
        assert status["controller"]["landed_poses"] == REPORTED
    finally:
        ctrl.close()


def test_bridge_done_without_a_foot_walks_on_the_planned_feet(step_control):
    sc = step_control()
    to_bridge(sc)
    ctrl = Controller(sc, lambda step: {})
    try:
        assert sc.execute(straight_plan(4))[0]
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"))
        assert end["state"] == "FINISHED" and end["landed_poses"] == PLANNED_ONLY
        ok, status = sc.command("status")
        assert status["controller"]["landed_poses"] == PLANNED_ONLY and status["controller"]["faults"] == {}
        time.sleep(0.3)
        assert sc.feet[-1]["right"]["pose"]["position"] == pytest.approx([1.0, -0.11, 0.0])
    finally:
        ctrl.close()
