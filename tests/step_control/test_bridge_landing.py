"""The Zenoh bridge's done message with the landed foot, over real Zenoh: robot/feet and the feedback show the actual
pose, a malformed foot is dropped and counted, and a done message without one keeps today's planned feet."""
from __future__ import annotations

import json
import threading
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


class LookaheadController:
    """An outside controller that takes steps ahead: it announces each start, lets a newer step message replace a
    step it has not started and drops the not-started ones above ``after`` on a stop."""

    def __init__(self, sc, offsets: dict[int, float], transfer: float = 0.08, swing: float = 0.04):
        self.sc, self.offsets, self.transfer, self.swing = sc, offsets, transfer, swing
        self.session = sc.router.session()
        self.pending: dict[int, dict] = {}
        self.started: list[tuple[int, float]] = []  # (index, planned y) as started
        self.stops: list[dict] = []
        self.lock = threading.Condition()
        self.closed = False
        self.subs = [self.session.declare_subscriber(f"{sc.ns}/step_control/bridge/step", self._on_step),
                     self.session.declare_subscriber(f"{sc.ns}/step_control/bridge/stop", self._on_stop)]
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_step(self, sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        with self.lock:
            self.pending[m["index"]] = m["step"]
            self.lock.notify_all()

    def _on_stop(self, sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        with self.lock:
            self.stops.append(m)
            for i in [i for i in self.pending if "after" in m and i > m["after"]]:
                del self.pending[i]

    def _put(self, msg: dict) -> None:
        self.session.put(f"{self.sc.ns}/step_control/bridge/done", msgpack.packb(msg),
                         encoding=zenoh.Encoding("application/msgpack"))

    def _run(self) -> None:
        while not self.closed:
            with self.lock:
                if not self.pending:
                    self.lock.wait(0.05)
                    continue
                index = min(self.pending)
            time.sleep(self.transfer)
            with self.lock:
                step = self.pending.pop(index, None)  # the newest version, unless dropped
            if step is None:
                continue
            self.started.append((index, step["foot"]["pose"]["position"][1]))
            self._put({"index": index, "started": True})
            time.sleep(self.swing)
            self._put({"index": index, "ok": True, **_left_by(step, self.offsets.get(index, 0.0))})

    def close(self) -> None:
        self.closed = True
        for s in self.subs:
            s.undeclare()
        self.session.close()


def _lookahead_bridge(sc, lookahead: int) -> None:
    bridge_set = parameter_sets()["step_control_bridge"].merged({"step_control": {"lookahead": lookahead}})
    msg = {"role": "step_control", "parameter_set": bridge_set.to_dict(), "stamp": time.time()}
    sc.client.put(f"{sc.ns}/params/active/step_control", msgpack.packb(msg),
                  encoding=zenoh.Encoding("application/msgpack"))
    sc.wait(lambda f: f["controller"] == "zenoh_bridge_controller", 10)


@pytest.mark.serial  # times a walk of the simulated robot: flaky under the parallel pass's load
def test_bridge_replaces_a_step_handed_ahead_until_the_controller_starts_it(step_control):
    sc = step_control()
    _lookahead_bridge(sc, 3)
    ctrl = LookaheadController(sc, {})
    try:
        assert sc.execute(straight_plan(10))[0]
        fb = sc.wait(lambda f: f["last_performed"] >= 2 and any(s["status"] == "sent" for s in f["steps"]), 10)
        fc = fb["first_changeable"]
        leg = "left" if fc % 2 == 0 else "right"
        # steps fc.. are handed over, not started: an update from the last started step replaces them
        new = straight_plan(6, first_index=fc - 1, x0=0.25 * (fc - 1), first_leg="right" if leg == "left" else "left",
                            plan_id="moved")
        for s in new.steps[1:]:
            s.foot.pose.position[1] += 0.02
        ok, reply = sc.execute(new)
        assert ok and reply["stitched"], reply
        # the controller may start step fc between the feedback and the update: step control then stitches after
        # it, and the steps still handed over (fc + 1 and fc + 2 at the least) are the ones replaced
        pivot = int(reply["pivot"])
        assert pivot <= fc, reply
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"), 10)
        assert end["state"] == "FINISHED", end["message"]
        started = dict(ctrl.started)
        moved = [i for i in range(pivot + 1, fc + 5) if i in started]
        assert moved and all(started[i] == pytest.approx((0.11 if i % 2 == 0 else -0.11) + 0.02) for i in moved)
        assert sorted(started) == list(range(fc + 5))  # every step started once, in order
    finally:
        ctrl.close()


def test_bridge_withdraws_a_step_handed_ahead_that_a_landing_made_unreachable(step_control):
    sc = step_control()
    _lookahead_bridge(sc, 2)
    ctrl = LookaheadController(sc, {2: -0.07})  # step 2 (left) slips 7 cm toward the right foot
    try:
        assert sc.execute(straight_plan(8))[0]
        held = sc.wait(lambda f: f["hold"] is not None, 10)
        assert held["hold"]["index"] == 3 and held["hold"]["kind"] == "landing" and held["last_performed"] == 2
        time.sleep(0.3)
        assert {"emergency": False, "after": 2} in ctrl.stops
        assert [i for i, _ in ctrl.started] == [0, 1, 2]  # step 3 was taken back before it started
        landed = sc.feet[-1]["left"]
        pivot = straight_plan(8).steps[2]
        pivot.foot.pose.position[:] = landed["pose"]["position"]
        steps = [pivot] + [s for s in straight_plan(8).steps[3:]]
        for s in steps[1:]:
            s.foot.pose.position[1] -= 0.07
        ok, reply = sc.execute({"id": "re-anchored", "steps": [s.to_dict() for s in steps]})
        assert ok and reply["pivot"] == 2, reply
        end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"), 10)
        assert end["state"] == "FINISHED" and end["holds"]["count"] == 1
        assert dict(ctrl.started)[3] == pytest.approx(-0.18)
    finally:
        ctrl.close()
