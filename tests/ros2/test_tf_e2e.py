"""TF through the real services (router, params, terrain, planner, step_control and the gateway, from the launcher):
a robot's TF publisher (a static base_link -> lidar_link pitched down, a dynamic world -> base_link that sways)
with a PointCloud2 in lidar_link gives the map the same cloud sent in the world frame gives; a cloud whose TF
is unknown or too old is refused and counted; a goal in base_link is transformed; the sole frames are read back
from /tf; a goal at (1e12, -1e12) is refused at once and the valid goal after it planned without waiting."""
import dataclasses
import tempfile
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import yaml

from common.apps.launcher import Launcher
from common.model import geometry as geo
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from services.ros2 import types, wire
from services.ros2.tf_buffer import Transform
from services.ros2.tf_listener import QOS_TF, QOS_TF_STATIC
from tests.polling import wait_until
from tests.procs import STATE_ROOT
from tests.ros2.rospeer import RosPeer
from tests.ros2.test_gateway_e2e import gateway_status as status

NS = "r2tf"
DOMAIN = 9
LIDAR_MOUNT = Transform.of([0.12, 0.0, 0.45], geo.quat_from_rpy(0.0, 0.5, 0.0))  # 0.5 rad pitched down


def base_pose(t: float) -> Transform:
    """world <- base_link at time ``t`` (s): standing at (0.3, -0.2), swaying a few centimetres and degrees."""
    return Transform.of([0.3 + 0.03 * np.sin(2.0 * t), -0.2 + 0.02 * np.cos(1.5 * t), 1.05],
                        geo.quat_from_rpy(0.02 * np.sin(t), 0.0, 0.3 + 0.05 * np.sin(t)))


def floor() -> np.ndarray:
    """World points of a floor with a 15 cm box on it, 2 cm apart (on the map's cell centres), round the robot and
    ahead of it."""
    xs, ys = np.meshgrid(np.arange(-0.6, 3.0, 0.02) + 0.01, np.arange(-1.2, 1.2, 0.02) + 0.01)
    z = np.where((xs > 1.6) & (xs < 2.0) & (np.abs(ys) < 0.3), 0.15, 0.0)
    return np.stack([xs.ravel(), ys.ravel(), z.ravel()], axis=1)


@pytest.fixture(scope="module")
def stack():
    """The services and the gateway, whose world-frame clouds take their sensor origin from lidar_link in TF (so
    the world-frame cloud's map is made from the same origin as the lidar_link one's)."""
    state = tempfile.mkdtemp(prefix=f"{NS}-", dir=STATE_ROOT)
    cfg = Path(state) / "ros2.yaml"
    cfg.write_text(yaml.safe_dump({"ros2": {"tf": {"sensor_frame": "lidar_link"}}}))
    launcher = Launcher(NS, None, "off", state, f"{state}/logs")
    launcher.start(ros2=["--ros2-domain", str(DOMAIN), "--ros2-config", str(cfg)])
    session = None
    stop = threading.Event()
    try:
        missing = launcher.wait_ready(120.0)
        assert not missing, f"services not up: {missing} (logs in {state}/logs)"
        opts = dataclasses.replace(session_options(connect=launcher.endpoint, mode="client", namespace=NS),
                                   timestamping=True)
        session = open_session(opts)
        peer = RosPeer(session, DOMAIN, name="robot_state_publisher")
        # the static mount first, latched, before the gateway's subscription asks (it reads the publisher's cache)
        static = peer.publisher("/tf_static", types.TF, QOS_TF_STATIC)
        static(peer.tf_message([("base_link", "lidar_link", LIDAR_MOUNT.translation, LIDAR_MOUNT.rotation,
                                 time.time_ns())]))
        dynamic = peer.publisher("/tf", types.TF, QOS_TF)

        def broadcast() -> None:
            while not stop.wait(0.05):  # 20 Hz, as a robot's state publisher
                now = time.time_ns()
                b = base_pose(now * 1e-9)
                dynamic(peer.tf_message([("world", "base_link", b.translation, b.rotation, now)]))

        threading.Thread(target=broadcast, daemon=True).start()
        time.sleep(0.5)
        yield session, peer, FootstepClient(session, NS)
        stop.set()
        peer.close()
    finally:
        stop.set()
        if session is not None:
            session.close()
        launcher.stop()


def heights(client, xy):
    out = client.request("terrain/query", {"positions": xy.tolist(), "fields": ["height", "known"],
                                           "format": "list"}, timeout=10.0)
    h = np.asarray(out["height"], dtype=float)
    return np.where(np.asarray(out["known"], bool), h, np.nan), int(out["version"])


def map_of(client, send, what):
    """The heights of the map a fresh terrain builds from three sends of ``send()``."""
    client.request("terrain/clear", {}, timeout=10.0)
    version = client.request("terrain/status", {}, timeout=5.0).get("version", 0)
    for _ in range(3):
        send()
        time.sleep(0.4)
    wait_until(lambda: client.request("terrain/status", {}, timeout=5.0).get("version", 0) > version, 30,
             f"the terrain fused the {what} clouds")
    time.sleep(2.0)  # the last of the three fused too
    xs, ys = np.meshgrid(np.arange(-0.4, 2.8, 0.05), np.arange(-1.0, 1.0, 0.05))
    return heights(client, np.stack([xs.ravel(), ys.ravel()], axis=1))[0]


def test_a_lidar_frame_cloud_through_tf_maps_like_the_world_frame_cloud(stack):
    session, peer, client = stack
    put = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
    world = floor()
    forwarded = []
    sub = session.declare_subscriber(f"{NS}/terrain/points",
                                     lambda s: forwarded.append(msgpack.unpackb(s.payload.to_bytes())))
    time.sleep(0.5)  # the subscription reaches the router before the first cloud
    try:
        def in_lidar():
            stamp = time.time_ns() - 100_000_000  # as a driver stamps a scan: when it began, a moment ago
            lidar = base_pose(stamp * 1e-9) * LIDAR_MOUNT
            put(peer.cloud(lidar.inverse().apply(world), frame="lidar_link", stamp_ns=stamp))
            forwarded.append(("sent", stamp, lidar.translation))

        before = status(client)
        via_tf = map_of(client, in_lidar, "lidar_link")
        after = status(client)
        assert after["clouds_via_tf"] - before["clouds_via_tf"] == 3, after
        # the origin that went with each cloud is the lidar's, from TF at the cloud's stamp (not a height guess)
        # (this test's own subscriber may miss a cloud on a loaded machine: sensor data is sent best-effort, so
        # each cloud it got is matched to the one sent by its stamp)
        sent = {stamp: origin for f in forwarded if isinstance(f, tuple) for _, stamp, origin in [f]}
        got = [f for f in forwarded if isinstance(f, dict)]
        assert len(got) >= 2, (len(got), after)
        for msg in got:
            stamp = min(sent, key=lambda ns: abs(ns * 1e-9 - float(msg["stamp"])))
            assert abs(stamp * 1e-9 - float(msg["stamp"])) < 1e-3, (msg["stamp"], sorted(sent))
            assert msg["origin"] == pytest.approx(sent[stamp], abs=1e-3)
        in_world = map_of(client, lambda: put(peer.cloud(world)), "world")
    finally:
        sub.undeclare()
    both = np.isfinite(via_tf) & np.isfinite(in_world)
    assert both.sum() > 0.8 * via_tf.size, (f"only {both.sum()} of {via_tf.size} cells mapped by both (via TF "
                                            f"{np.isfinite(via_tf).sum()}, world {np.isfinite(in_world).sum()})")
    assert np.isfinite(via_tf).sum() == pytest.approx(np.isfinite(in_world).sum(), rel=0.02)
    diff = np.abs(via_tf[both] - in_world[both])
    p95 = float(np.percentile(diff, 95))
    print(f"map difference (lidar_link via TF vs world): p95 {p95 * 1e3:.2f} mm, max {diff.max() * 1e3:.2f} mm, "
          f"{both.sum()} cells")
    assert p95 <= 0.005
    top = np.nanmedian(np.where(both, via_tf, np.nan).reshape(40, 64)[14:26, 41:47])
    assert top == pytest.approx(0.15, abs=0.01), "the box stands where it is in the world"


def test_clouds_with_unknown_or_too_old_tf_are_refused_and_counted(stack):
    _, peer, client = stack
    put = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
    before = status(client)
    put(peer.cloud(np.zeros((50, 3)), frame="camera_link"))
    after = wait_until(lambda: (s := status(client))["cloud_refusals"].get("no TF", 0) >
                     before["cloud_refusals"].get("no TF", 0) and s, 10, "a refused cloud")
    assert "camera_link" in after["last_cloud_refusal"] and "not in the TF tree" in after["last_cloud_refusal"]
    put(peer.cloud(np.zeros((50, 3)), frame="lidar_link", stamp_ns=time.time_ns() - 30 * 1_000_000_000))
    after = wait_until(lambda: (s := status(client))["cloud_refusals"].get("TF too old", 0) >
                     before["cloud_refusals"].get("TF too old", 0) and s, 10, "a cloud too old for TF")
    assert "ros2/tf/cache_s" in after["last_cloud_refusal"]
    assert after["clouds"] == before["clouds"], "no refused cloud reaches the terrain"
    assert after["dropped"]["clouds refused"] >= before["dropped"].get("clouds refused", 0) + 2


def test_the_sole_frames_are_read_back_from_tf(stack):
    session, peer, client = stack
    tf = peer.subscription("/tf", types.TF, QOS_TF)
    feet = []
    sub = session.declare_subscriber(f"{NS}/robot/feet", lambda s: feet.append(msgpack.unpackb(s.payload.to_bytes())))
    try:
        got = {}
        deadline = time.monotonic() + 10
        while len(got) < 3 and time.monotonic() < deadline:
            _, msg = tf.get(timeout=5)
            for ts in msg.transforms:
                if ts.child_frame_id in ("l_sole", "r_sole", "base_footprint"):
                    got[ts.child_frame_id] = ts
        wait_until(lambda: feet, 5, "robot/feet")
    finally:
        sub.undeclare()
    assert set(got) == {"l_sole", "r_sole", "base_footprint"}
    assert all(ts.header.frame_id == "world" for ts in got.values())
    f = feet[-1]
    for frame, leg in (("l_sole", "left"), ("r_sole", "right")):
        t = got[frame].transform.translation
        assert [t.x, t.y, t.z] == pytest.approx(f[leg]["pose"]["position"], abs=1e-6)
    c = got["base_footprint"].transform.translation
    mid = 0.5 * (np.asarray(f["left"]["pose"]["position"]) + np.asarray(f["right"]["pose"]["position"]))
    assert [c.x, c.y, c.z] == pytest.approx(mid, abs=1e-6)
    assert status(client)["tf"]["sole_frames_sent"] > 0


def test_a_goal_in_base_link_is_transformed_and_a_far_off_goal_costs_nothing(stack):
    _, peer, client = stack
    put = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
    for _ in range(3):
        put(peer.cloud(floor()))
        time.sleep(0.3)
    paths = peer.subscription("/footstep_plan", types.PATH)
    goals = peer.publisher("/goal_pose", types.POSE)
    time.sleep(0.5)
    # 1 m ahead of base_link, which TF puts at about (0.3, -0.2) facing 0.3 rad left
    goals(peer.pose_stamped(1.0, 0.0, frame="base_link"))
    _, path = paths.get(timeout=30)
    assert all(p.header.frame_id == "world" for p in path.poses)
    want = (base_pose(time.time()) * Transform.of([1.0, 0.0, 0.0], [0, 0, 0, 1])).translation
    end = path.poses[-1].pose.position
    assert abs(end.x - want[0]) < 0.3 and abs(end.y - want[1]) < 0.3, ((end.x, end.y), want)
    client.request("step_control/command", {"command": "stop"}, timeout=5.0)
    time.sleep(1.0)
    while not paths.empty():
        paths.get()
    before = status(client)
    goals(peer.pose_stamped(1e12, -1e12))
    time.sleep(0.2)
    t0 = time.monotonic()
    goals(peer.pose_stamped(0.8, 0.3))
    paths.get(timeout=10)
    latency = time.monotonic() - t0
    after = status(client)
    print(f"valid goal after a (1e12, -1e12) goal: Path {latency:.2f} s after its sample")
    assert after["goal_refusals"]["counts"].get("far off", 0) == before["goal_refusals"]["counts"].get("far off", 0) + 1
    assert "1e+12" in after["goal_refusals"]["last"]
    assert latency < 5.0  # the planning time of a short walk on a loaded machine; before: about 30 s


def test_an_action_goal_beyond_reach_ends_aborted_with_the_reason(stack):
    _, peer, client = stack
    T = peer.T
    a = types.ACTION
    send = peer.client("/plan_footsteps/_action/send_goal", f"{a}_SendGoal")
    result = peer.client("/plan_footsteps/_action/get_result", f"{a}_GetResult")
    uuid = T["unique_identifier_msgs/msg/UUID"](uuid=np.arange(16, dtype=np.uint8) + 100)
    goal = T[f"{a}_Goal"](goal=peer.pose_stamped(2000.0, 0.0), start=[], max_planning_time=1.0, max_expansions=0,
                          execute=True, waypoints=[])
    t0 = time.monotonic()
    assert send(T[f"{a}_SendGoal_Request"](goal_id=uuid, goal=goal))[1].accepted
    _, res, _ = result(T[f"{a}_GetResult_Request"](goal_id=uuid), timeout=10)
    assert time.monotonic() - t0 < 2.0
    assert res.status == 6, res  # ABORTED
    assert res.result.status == "INVALID_GOAL" and "beyond the navigation's reach" in res.result.message
    assert res.result.walk_id == -1
