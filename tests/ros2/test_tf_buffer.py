"""The transform buffer against hand-computed transforms: chains, interpolation, time limits, waiting."""
import threading
import time

import numpy as np
import pytest

from common.model import geometry as geo
from services.ros2.tf_buffer import (
    NotConnected,
    NotYet,
    TfError,
    TooOld,
    Transform,
    TransformBuffer,
    UnknownFrame,
    slerp,
)

S = 1_000_000_000


def tf(x=0.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0) -> Transform:
    return Transform.of([x, y, z], geo.quat_from_rpy(roll, pitch, yaw))


def test_a_chain_composes_through_the_common_ancestor():
    buf = TransformBuffer()
    buf.set("world", "base_link", 5 * S, tf(1.0, 2.0, 1.0, yaw=np.pi / 2))
    buf.set("base_link", "lidar_link", 0, tf(0.2, 0.0, 0.5, pitch=0.3), static=True)
    buf.set("world", "odom", 0, tf(-1.0, 0.0, 0.0), static=True)
    t = buf.lookup("world", "/lidar_link", 5 * S)
    # the lidar's origin: base_link's position plus the mount offset turned by base_link's yaw
    assert t.translation == pytest.approx([1.0, 2.2, 1.5])
    p = t.apply(np.array([[1.0, 0.0, 0.0]]))[0]  # 1 m along the pitched-down lidar's x axis
    assert p == pytest.approx([1.0, 2.2 + np.cos(0.3), 1.5 - np.sin(0.3)])
    # a sibling branch: odom <- lidar goes up to world and down again
    o = buf.lookup("odom", "lidar_link", 5 * S)
    assert o.translation == pytest.approx([2.0, 2.2, 1.5])
    back = buf.lookup("lidar_link", "odom", 5 * S) * o
    assert back.translation == pytest.approx([0, 0, 0], abs=1e-12)
    assert abs(back.rotation[3]) == pytest.approx(1.0)


def test_lookup_interpolates_translation_linearly_and_rotation_by_slerp():
    buf = TransformBuffer()
    buf.set("world", "base_link", 10 * S, tf(0.0, 0.0, 0.0, yaw=0.0))
    buf.set("world", "base_link", 11 * S, tf(2.0, 0.0, 0.0, yaw=1.0))
    t = buf.lookup("world", "base_link", 10 * S + S // 4)
    assert t.translation == pytest.approx([0.5, 0.0, 0.0])
    assert geo.yaw_from_quat(t.rotation) == pytest.approx(0.25)
    assert buf.lookup("world", "base_link", 0).translation == pytest.approx([2.0, 0, 0])  # 0: the latest


def test_slerp_takes_the_short_way_and_stays_unit():
    a, b = geo.quat_from_yaw(3.0), -geo.quat_from_yaw(-3.0)  # the same two rotations, b's sign flipped
    mid = slerp(a, b, 0.5)
    assert np.linalg.norm(mid) == pytest.approx(1.0)
    assert abs(geo.wrap_angle(geo.yaw_from_quat(mid) - np.pi)) < 1e-9


def test_old_and_future_times_are_refused_with_their_reason():
    buf = TransformBuffer(cache_s=2.0)
    for i in range(50):  # 5 s at 10 Hz: only the last 2 s stay
        buf.set("world", "base_link", 100 * S + i * S // 10, tf(0.1 * i))
    with pytest.raises(TooOld, match="older than its oldest"):
        buf.lookup("world", "base_link", 100 * S + S)
    assert buf.lookup("world", "base_link", 100 * S + 3 * S).translation[0] == pytest.approx(3.0)
    with pytest.raises(NotYet, match="newer than its newest"):
        buf.lookup("world", "base_link", 106 * S)
    assert buf.frames()["base_link"]["span_s"] == pytest.approx(2.0)


def test_static_links_hold_at_any_time_and_the_latest_common_time_is_the_chains():
    buf = TransformBuffer()
    buf.set("base_link", "lidar_link", 1, tf(z=0.5), static=True)
    assert buf.lookup("base_link", "lidar_link", 999 * S).translation[2] == pytest.approx(0.5)
    buf.set("map", "odom", 4 * S, tf(x=1.0))
    buf.set("map", "odom", 6 * S, tf(x=3.0))
    buf.set("odom", "base_link", 4 * S, tf(y=1.0))
    buf.set("odom", "base_link", 5 * S, tf(y=2.0))
    t = buf.lookup("map", "lidar_link", 0)  # at 5 s: the newest time both dynamic links have
    assert t.translation == pytest.approx([2.0, 2.0, 0.5])


def test_unknown_and_disconnected_frames_say_so():
    buf = TransformBuffer()
    with pytest.raises(UnknownFrame, match="no transform received yet"):
        buf.lookup("world", "lidar_link")
    buf.set("world", "base_link", S, tf())
    buf.set("camera_rig", "camera", S, tf(), static=True)
    with pytest.raises(NotConnected, match="roots are 'world' and 'camera_rig'"):
        buf.lookup("world", "camera")
    with pytest.raises(UnknownFrame, match="'nowhere'"):
        buf.lookup("world", "nowhere")
    assert buf.lookup("world", "world").translation == pytest.approx([0, 0, 0])


def test_bad_transforms_are_refused_and_a_new_parent_starts_the_frame_afresh():
    buf = TransformBuffer()
    with pytest.raises(ValueError):
        buf.set("a", "a", S, tf())
    with pytest.raises(ValueError):
        buf.set("", "a", S, tf())
    with pytest.raises(ValueError):
        Transform.of([float("nan"), 0, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError):
        Transform.of([0, 0, 0], [0, 0, 0, 0])
    buf.set("world", "base_link", S, tf(x=1.0))
    buf.set("odom", "base_link", 2 * S, tf(x=2.0))
    assert buf.frames()["base_link"] == pytest.approx(
        {"parent": "odom", "static": False, "samples": 1, "span_s": 0.0, "age_s": buf.frames()["base_link"]["age_s"]})
    buf.set("base_link", "odom", 2 * S, tf())  # a loop: lookups through it fail, they never hang
    with pytest.raises(TfError, match="loop"):
        buf.lookup("world", "base_link", 2 * S)


def test_wait_returns_when_the_sample_arrives_and_refuses_old_times_at_once():
    buf = TransformBuffer()
    buf.set("world", "base_link", 10 * S, tf(x=0.0))

    def later():
        time.sleep(0.1)
        buf.set("world", "base_link", 11 * S, tf(x=1.0))

    threading.Thread(target=later).start()
    t0 = time.monotonic()
    got = buf.wait("world", "base_link", 10 * S + S // 2, timeout=2.0)
    assert got.translation[0] == pytest.approx(0.5)
    assert time.monotonic() - t0 < 1.5
    t0 = time.monotonic()
    with pytest.raises(TooOld):
        buf.wait("world", "base_link", 9 * S, timeout=2.0)
    with pytest.raises(NotYet):
        buf.wait("world", "base_link", 20 * S, timeout=0.1)
    assert time.monotonic() - t0 < 1.0
