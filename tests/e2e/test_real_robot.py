"""The real robot through the real services: an outside walking controller on the shipped bridge set that lands
every foot off its plan and says where, one that lands every foot toward the other one, one that reports no pose,
a box put onto the queued steps mid-walk and a map that changes faster than the planner takes it.

The map comes from a sensor of the test's own (dense scans of the ground, and of the box once it is there, on
``{ns}/terrain/points``), so the box is in the world exactly from the moment the test puts it there.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import msgpack
import numpy as np
import pytest
import zenoh

from common.apps.launcher import Launcher
from common.model import codec
from common.model.messages import Feet, Pose
from common.pluginlib.config import parameter_sets
from common.runtime.client import FootstepClient
from common.walking.navigation_link import NavigationSettings
from common.walking.walk_driver import Navigator
from common.walking.zenoh_link import ZenohNavigationLink, walk_to
from tests.e2e.stacks import launched

NS = "realrobot"
AHEAD = 2.4  # m each test walks on from where the last one ended


@dataclass
class Box:
    x: float
    y: float
    size: float
    height: float

    def covers(self, x: np.ndarray, y: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Points on the box's top, ``margin`` in from its edges."""
        half = self.size / 2 - margin
        return (np.abs(x - self.x) < half) & (np.abs(y - self.y) < half)


@dataclass
class GroundSensor:
    """Publishes dense scans of flat ground (and the boxes put there) at 5 Hz, from a head above the robot's feet:
    from 1 m behind them to 3.2 m ahead."""

    session: zenoh.Session
    boxes: list[Box] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)
    x: float = 0.0
    period: float = 0.2  # s between scans

    def __post_init__(self) -> None:
        self.pub = self.session.declare_publisher(f"{NS}/terrain/points")
        self.sub = self.session.declare_subscriber(f"{NS}/robot/feet", self._on_feet)
        self.lock = threading.Lock()
        self.seq = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_feet(self, sample) -> None:
        feet = Feet.from_dict(codec.decode(sample.payload.to_bytes(), str(sample.encoding))[0])
        self.x = feet.center().x

    def put_box(self, box: Box) -> None:
        with self.lock:
            self.boxes.append(box)

    def _cloud(self) -> np.ndarray:
        x0 = 0.02 * round((self.x - 1.0) / 0.02) + 0.01  # one point on each 2 cm cell's centre
        xs, ys = np.meshgrid(np.arange(x0, x0 + 4.2, 0.02), np.arange(-1.19, 1.2, 0.02), indexing="ij")
        x, y = xs.ravel(), ys.ravel()
        z = np.zeros_like(x)
        parts = []
        with self.lock:
            boxes = list(self.boxes)
        for b in boxes:
            inside = b.covers(x, y)
            x, y, z = x[~inside], y[~inside], z[~inside]
            bx, by = np.meshgrid(np.arange(b.x - b.size / 2 + 0.005, b.x + b.size / 2, 0.01),
                                 np.arange(b.y - b.size / 2 + 0.005, b.y + b.size / 2, 0.01), indexing="ij")
            parts.append(np.column_stack([bx.ravel(), by.ravel(), np.full(bx.size, b.height)]))
        return np.vstack([np.column_stack([x, y, z]), *parts]).astype(np.float32)

    def _run(self) -> None:
        while not self.stop.wait(self.period):
            msg = {"points": self._cloud(), "origin": [self.x, 0.0, 2.0], "orientation": [0.0, 0.0, 0.0, 1.0],
                   "stamp": time.time(), "frame": "world", "sensor": "test", "seq": self.seq}
            self.seq += 1
            self.pub.put(codec.encode(msg), encoding=zenoh.Encoding(codec.ENCODING_MSGPACK))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.sub.undeclare()
        self.pub.undeclare()


class OutsideController:
    """A walking controller outside the project on the bridge keys: plain zenoh + msgpack. Each step takes
    ``duration`` and lands ``lateral`` m to the foot's own left; ``report_pose`` says where in the done message."""

    def __init__(self, session: zenoh.Session, lateral: float, report_pose: bool, duration: float = 0.06,
                 inward: bool = False):
        self.session, self.lateral, self.report_pose, self.duration = session, lateral, report_pose, duration
        self.inward = inward  # lateral is toward the other foot instead
        self.landed: dict[int, dict] = {}
        self.sub = session.declare_subscriber(f"{NS}/step_control/bridge/step", self._on_step)

    def _on_step(self, sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        threading.Thread(target=self._walk, args=(m,), daemon=True).start()

    def _walk(self, m: dict) -> None:
        time.sleep(self.duration)
        foot = m["step"]["foot"]
        yaw = 2.0 * math.atan2(foot["pose"]["orientation"][2], foot["pose"]["orientation"][3])
        pos = list(foot["pose"]["position"])
        lateral = -self.lateral if self.inward and foot["leg"] == "left" else self.lateral
        pos[0] -= lateral * math.sin(yaw)
        pos[1] += lateral * math.cos(yaw)
        landed = {"leg": foot["leg"], "pose": {"position": pos, "orientation": foot["pose"]["orientation"]}}
        self.landed[m["index"]] = landed
        done = {"index": m["index"], "ok": True, **({"foot": landed} if self.report_pose else {})}
        self.session.put(f"{NS}/step_control/bridge/done", msgpack.packb(done),
                         encoding=zenoh.Encoding("application/msgpack"))

    def close(self) -> None:
        self.sub.undeclare()


@dataclass
class Stack:
    launcher: Launcher
    session: zenoh.Session
    client: FootstepClient
    sensor: GroundSensor


@pytest.fixture(scope="module")
def stack():
    with launched(NS, 0.3) as (launcher, session):
        client = FootstepClient(session, NS)
        sensor = GroundSensor(session)
        try:
            deadline = time.monotonic() + 20.0
            while client.request("terrain/status").get("known_cells", 0) < 20000:
                assert time.monotonic() < deadline, "the test's scans did not make a map"
                time.sleep(0.2)
            yield Stack(launcher, session, client, sensor)
        finally:
            sensor.close()


def _use(stack: Stack, set_name: str, controller: str) -> None:
    """Activate ``set_name`` for step control and wait until its controller runs."""
    stack.client.request("params/activate", {"role": "step_control", "name": set_name})
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        fb = stack.client.request("step_control/status")["feedback"]
        if fb["controller"] == controller and fb["state"] in ("READY", "FINISHED", "FAILED"):
            return
        time.sleep(0.1)
    raise AssertionError(f"step control did not take {set_name}: {fb}")


def _goal(stack: Stack, ahead: float = AHEAD) -> Pose:
    """``ahead`` metres on from where the robot stands, on the line y = 0."""
    return Pose.from_xyz_rpy(_feet(stack).center().x + ahead, 0.0, 0.0)


def _feet(stack: Stack) -> Feet:
    link = ZenohNavigationLink(stack.session, NS)
    try:
        return link.feet()
    finally:
        link.close()


@pytest.mark.timeout(120)
def test_an_outside_controller_that_lands_every_foot_2_cm_off_still_ends_at_the_goal(stack):
    _use(stack, "step_control_bridge", "zenoh_bridge_controller")
    ctrl = OutsideController(stack.session, lateral=0.02, report_pose=True)
    lines: list[str] = []
    try:
        rep = walk_to(stack.session, NS, _goal(stack), settings=NavigationSettings(timeout=60), say=lines.append)
        time.sleep(0.3)
        feet = _feet(stack)
        status = stack.client.request("step_control/status")
    finally:
        ctrl.close()
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05 and rep.walks == 1 and rep.refused == 0, text
    last = max(ctrl.landed)
    landed = ctrl.landed[last]
    # robot/feet is where the foot really landed (2 cm to its left), not the plan
    assert list(feet[landed["leg"]].pose.position) == pytest.approx(landed["pose"]["position"], abs=1e-9)
    fb = status["feedback"]
    assert status["controller"]["landed_poses"] == fb["landed_poses"] == "reported"
    assert all(r["error"]["position_m"] == pytest.approx(0.02, abs=1e-6) for r in fb["landings"])
    assert fb["holds"]["max_s"] <= 1.0


@pytest.mark.timeout(120)
def test_a_controller_that_reports_no_pose_still_walks_and_status_says_so(stack):
    _use(stack, "step_control_bridge", "zenoh_bridge_controller")
    ctrl = OutsideController(stack.session, lateral=0.0, report_pose=False)
    try:
        rep = walk_to(stack.session, NS, _goal(stack), settings=NavigationSettings(timeout=60))
        status = stack.client.request("step_control/status")
    finally:
        ctrl.close()
    assert rep.reached and rep.walks == 1, rep.events[-5:]
    assert status["controller"]["landed_poses"] == "planned (the controller reports no landed pose)"
    assert all(not r["reported"] for r in status["feedback"]["landings"])


@pytest.mark.timeout(120)
def test_a_box_put_onto_the_queued_steps_mid_walk_is_never_stepped_on(stack):
    """The box lands on a queued step some 1.2 m ahead. Step control holds the steps the new map rejects and the
    navigator replans around them; the robot either reaches the goal or, when the planner finds no way on from
    where it stands, stands before the rejected step saying why. It never steps on the box."""
    _use(stack, "step_control", "simulated_walking_controller")
    landings: dict[tuple[int, int], dict] = {}
    holds: dict[float, dict] = {}
    lines: list[str] = []

    def on_fb(s):
        fb, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
        for r in fb.get("landings", []):
            landings[(fb["walk_id"], r["index"])] = r
        if fb.get("hold"):
            holds[fb["hold"]["since"]] = fb["hold"]
        if fb.get("message", "").startswith(("map version", "holding")) and (not lines or lines[-1] != fb["message"]):
            lines.append(f"step control: {fb['message']}")
    sub = stack.session.declare_subscriber(f"{NS}/step_control/feedback", on_fb)
    link = ZenohNavigationLink(stack.session, NS)
    nav = Navigator(link, NavigationSettings(timeout=60), say=lines.append)
    result: dict = {}
    stop = threading.Event()
    goal = _goal(stack, 3.0)
    walker = threading.Thread(target=lambda: result.setdefault("rep", nav.walk_to(goal, stop)), daemon=True)
    walker.start()
    box = None
    stuck = None
    x0 = _feet(stack).center().x
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and box is None:
            fb = link.latest_feedback()
            done = int(fb.get("last_performed", -1)) if fb.get("state") == "ACTIVE" else -1
            # a queued step some 1.2 m on (time to map the box and replan; room to pass it before the goal)
            ahead = sorted(i for i in nav.steps if i >= done + 3 and nav.steps[i].foot.pose.x >= x0 + 1.1)
            if done >= 1 and ahead:
                target = nav.steps[ahead[0]].foot.pose
                box = Box(target.x, target.y, 0.25, 0.35)
                stack.sensor.put_box(box)
                lines.append(f"test: box put on step {ahead[0]} at ({target.x:.2f}, {target.y:.2f}) after step {done}")
            time.sleep(0.01)
        assert box is not None, "\n".join(lines)
        deadline = time.monotonic() + 40
        standing = (-1, time.monotonic())
        while walker.is_alive() and time.monotonic() < deadline:
            fb = link.latest_feedback()
            if fb.get("last_performed") != standing[0]:
                standing = (fb.get("last_performed"), time.monotonic())
            elif time.monotonic() - standing[1] > 3.0 and fb.get("state") in ("ACTIVE", "PAUSED"):
                stuck = fb  # no plan on from here: the robot stands before what the map rejects
                stop.set()
            walker.join(0.1)
        walker.join(10)
        if stuck is not None:
            stack.client.request("step_control/command", {"command": "stop"})
    finally:
        sub.undeclare()
        link.close()
        stack.sensor.boxes.clear()
    rep = result["rep"]
    text = "\n".join(lines)
    assert rep.stitched >= 1 and rep.refused == 0, text
    if stuck is None:
        assert rep.reached and rep.goal_error_m <= 0.05, text
    else:
        rejected = stuck["invalid_steps"] or ([stuck["hold"]] if stuck.get("hold") else [])
        assert rejected and stuck["last_performed"] < min(int(b["index"]) for b in rejected), text
        assert "NO_SOLUTION" in text, text
    # judged by where the feet actually landed: no point of a landed sole's contact grid (the planner's foot model,
    # foot_contact_support/samples) is on the box; the box edge is known to the map's 2 cm cells
    foot = parameter_sets()["default"]
    fx, fy = foot.get_float("foot/size/x"), foot.get_float("foot/size/y")
    nx, ny = foot.get("foot_contact_support/samples")
    u, v = np.meshgrid((np.arange(nx) + 0.5) / nx * fx - fx / 2, (np.arange(ny) + 0.5) / ny * fy - fy / 2)
    for (_walk, index), r in landings.items():
        p = r["actual"]
        yaw = 2.0 * math.atan2(p["orientation"][2], p["orientation"][3])
        x = p["position"][0] + math.cos(yaw) * u - math.sin(yaw) * v
        y = p["position"][1] + math.sin(yaw) * u + math.cos(yaw) * v
        assert not box.covers(x, y, 0.01).any(), f"step {index} landed on the box at {p['position']}\n{text}"
    long = [h for h in holds.values() if h["held_s"] > 1.0 and (stuck is None or h["index"] <= stuck["last_performed"])]
    assert not long, f"{long}\n{text}"


class HoldWatch:
    """Every hold and message of step control's feedback while a test walks."""

    def __init__(self, session: zenoh.Session):
        self.holds: dict[tuple[int, float], dict] = {}
        self.messages: list[str] = []
        self.sub = session.declare_subscriber(f"{NS}/step_control/feedback", self._on_fb)

    def _on_fb(self, s) -> None:
        fb, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
        if fb.get("hold"):
            h = fb["hold"]
            self.holds[(h["index"], h["since"])] = h
        if fb.get("message") and (not self.messages or self.messages[-1] != fb["message"]):
            self.messages.append(fb["message"])

    def close(self) -> None:
        self.sub.undeclare()


@pytest.mark.timeout(120)
def test_feet_landing_2_5_cm_toward_the_other_foot_walk_on_without_holding_for_a_replan(stack):
    """Every foot lands 2.5 cm toward the other one: the next step, planned 0.20-0.22 m to the side, is then just
    out of reach. Step control moves it the least within reach (max_adjustment) instead of holding the robot for a
    replan each time, and the walk still ends within 0.05 m of the goal."""
    _use(stack, "step_control_bridge", "zenoh_bridge_controller")
    ctrl = OutsideController(stack.session, lateral=0.025, report_pose=True, inward=True)
    watch = HoldWatch(stack.session)
    lines: list[str] = []
    try:
        rep = walk_to(stack.session, NS, _goal(stack), settings=NavigationSettings(timeout=60), say=lines.append)
    finally:
        ctrl.close()
        watch.close()
    text = "\n".join(lines + watch.messages)
    assert rep.reached and rep.goal_error_m <= 0.05 and rep.walks == 1 and rep.refused == 0, text
    assert any("moved" in m and "to be reachable" in m for m in watch.messages), text
    landing = [h for h in watch.holds.values() if h["kind"] == "landing"]
    assert not landing, f"{landing}\n{text}"


@pytest.mark.timeout(120)
def test_a_map_changing_faster_than_the_planner_takes_it_does_not_hold_the_robot(stack):
    """Scans at 20 Hz: a new map version every few tens of ms, faster than the planner takes each one. A step
    waiting for a verdict on the newest version stood as long as the map kept changing; a verdict on a version
    replaced less than map_check_lag ago sends it, and no hold lasts a second."""
    _use(stack, "step_control", "simulated_walking_controller")
    watch = HoldWatch(stack.session)
    stack.sensor.period = 0.05
    lines: list[str] = []
    try:
        rep = walk_to(stack.session, NS, _goal(stack), settings=NavigationSettings(timeout=60), say=lines.append)
        status = stack.client.request("step_control/status")
    finally:
        stack.sensor.period = 0.2
        watch.close()
    text = "\n".join(lines + watch.messages[-30:])
    assert rep.reached and rep.walks == 1, text
    assert status["feedback"]["terrain_version"] > 0
    long = [h for h in watch.holds.values() if h["held_s"] > 1.0]
    assert not long and status["feedback"]["holds"]["max_s"] <= 1.0, f"{long}\n{text}"
