"""Synthetic worlds and simulated sensors: exact ground truth a planner test can rely on."""
from dataclasses import replace

import numpy as np
import pytest

from common.sim.lidar import DepthCamera, SensorPose, SpinningLidar, scan, sensor_pose_for_feet
from common.sim.worlds import World, box, cinder_block, goal_pose, ground, make_world, ramp, rasterize
from services.terrain.sim_sensor import SimSensor

RISE = np.tan(np.deg2rad(15.0))


def test_pitch_ramp_profile_and_normals():
    w = make_world("pitch_ramp")
    x = np.array([0.3, 0.6, 1.1, 1.6, 1.9, 2.2, 2.7, 3.2, 3.5])
    expected = [0.0, 0.0, 0.5 * RISE, RISE, RISE, RISE, 0.5 * RISE, 0.0, 0.0]
    np.testing.assert_allclose(w.height(x, np.zeros_like(x)), expected, atol=1e-9)
    n = w.normal(np.array([1.1, 1.9, 2.7]), np.zeros(3))
    np.testing.assert_allclose(np.degrees(np.arccos(n[:, 2])), [15, 0, 15], atol=1e-6)
    assert n[0, 0] < 0 < n[2, 0]
    assert w.height(1.1, 0.85) == 0.0  # 1.6 m wide


def test_chevron_hurdle_layout_is_walkable_on_the_lane_centre():
    w = make_world("chevron_hurdle")
    for apex in (1.0, 2.0):
        xs, ys = np.meshgrid(np.linspace(apex - 0.19, apex + 0.19, 20), np.linspace(-0.19, 0.19, 20))
        np.testing.assert_allclose(w.height(xs, ys), 0.15)  # a flat 0.4 x 0.4 landing at the apex
    xs, ys = np.meshgrid(np.linspace(1.21, 1.79, 30), np.linspace(-0.19, 0.19, 20))
    assert w.height(xs, ys).max() == 0.0  # ground between the two chevrons
    # the arms reach the edges of the 2 m lane at 45 degrees
    assert w.height(0.15, 0.85) == pytest.approx(0.15) and w.height(0.15, -0.85) == pytest.approx(0.15)
    assert w.height(3.5, 0.0) == 0.0 and goal_pose("chevron_hurdle") == (3.0, 0.0, 0.0)


def test_scenarios_by_name():
    assert make_world("flat").height(2.0, 1.0) == 0.0
    mixed = make_world("mixed")
    assert mixed.height(1.9, 0.0) == pytest.approx(RISE) and mixed.height(4.2, 0.0) == pytest.approx(0.15)
    assert goal_pose("mixed") == (5.0, 0.0, 0.0) and goal_pose("pitch_ramp") == (3.6, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_world("moon")


def test_new_world_in_a_few_lines_with_a_rotated_block():
    w = World([ground(), cinder_block(1.0, 0.0, yaw=np.pi / 2), box((2.0, 0.0, 0.1), (0.4, 0.4, 0.2), (0.2, 0.0, 0.0))])
    assert w.height(1.0, 0.15) == pytest.approx(0.15) and w.height(1.15, 0.0) == 0.0  # long side along y
    n = w.normal(2.0, 0.0)
    assert np.degrees(np.arccos(n[2])) == pytest.approx(np.degrees(0.2), abs=1e-6)  # tilted top face


def test_raycast_hits_the_block_face_at_the_right_distance():
    w = World([ground(), cinder_block(2.0, 0.0)])
    t, n = w.raycast(np.array([[0.0, 0.0, 0.1]]), np.array([[1.0, 0.0, 0.0]]))
    assert t[0] == pytest.approx(1.8) and np.allclose(n[0], [-1, 0, 0])
    t, _ = w.raycast(np.array([[0.0, 0.0, 0.5]]), np.array([[0.0, 0.0, 1.0]]))
    assert np.isinf(t[0])


def test_ramp_primitive_any_yaw():
    r = World([ground(), ramp(0.0, 1.0, 0.2, 1.0, yaw=np.pi / 2)])
    assert r.height(0.0, 0.5) == pytest.approx(0.1, abs=1e-9) and r.height(0.6, 0.5) == 0.0


def test_lidar_and_depth_camera_points_respect_range_and_noise():
    w = make_world("flat")
    pose = SensorPose(np.array([0.0, 0.0, 1.6]), 0.0)
    lidar = SpinningLidar(noise=0.0)
    pts, origin = scan(w, pose, lidar)
    assert pts.dtype == np.float32 and pts.shape[1] == 3 and len(pts) > 10000
    d = np.linalg.norm(pts - origin, axis=1)
    assert d.min() >= lidar.min_range - 1e-6 and d.max() <= lidar.max_range + 1e-6
    assert np.abs(pts[:, 2]).max() < 1e-4  # exact without noise
    noisy, _ = scan(w, pose, SpinningLidar(noise=0.02), np.random.default_rng(1))
    assert 0.005 < noisy[:, 2].std() < 0.03
    cam, _ = scan(w, pose, DepthCamera(noise=0.0))
    assert (cam[:, 0] > 0).all() and np.linalg.norm(cam - origin, axis=1).max() <= DepthCamera().max_range
    turned, _ = scan(w, SensorPose(np.array([0.0, 0.0, 1.6]), np.pi / 2), DepthCamera(noise=0.0))
    assert (turned[:, 1] > 0).all()


def test_sensor_pose_follows_feet():
    feet = {"left": {"leg": "left", "pose": {"position": [1.0, 0.11, 0.2], "orientation": [0, 0, 0.7071068, 0.7071068]}},
            "right": {"leg": "right", "pose": {"position": [1.0, -0.11, 0.2], "orientation": [0, 0, 0.7071068, 0.7071068]}}}
    p = sensor_pose_for_feet(feet)
    np.testing.assert_allclose(p.position, [1.0, 0.0, 1.8])
    assert p.yaw == pytest.approx(np.pi / 2)
    assert sensor_pose_for_feet((2.0, 1.0, 0.3)).yaw == pytest.approx(0.3)


def test_rasterize_is_ground_truth():
    w = make_world("mixed")
    m = rasterize(w, 0.02, (0.0, 6.0), (-1.0, 1.0))
    rows, cols = np.nonzero(np.isfinite(m.height))
    x, y = m.cell_centers(rows, cols)
    np.testing.assert_allclose(m.height[rows, cols], w.height(x, y), atol=1e-6)
    assert m.heights_at([[4.2, 0.0]])[0] == pytest.approx(0.15, abs=1e-6)


def _feet_at(x: float) -> dict:
    return {leg: {"leg": leg, "pose": {"position": [x, y, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}}
            for leg, y in (("left", 0.11), ("right", -0.11))}


def test_a_late_box_appears_on_its_trigger_the_same_for_the_same_seed():
    w = make_world("flat_late_box")
    assert w.height(1.45, 0.0) == 0.0 and w.appeared(1, 100.0) == [] and w.appeared(2, 0.0) == [0]
    truth = w.at(steps=2, seed=5)
    box = w.late[0]
    cx, cy, _ = box.center(5)
    assert truth.height(cx, cy) == pytest.approx(0.35) and abs(cy) <= box.jitter
    assert box.center(5) == w.late[0].center(5) and box.center(5) != box.center(6)
    corners = box.footprint(5)
    assert corners[:, 0].min() == pytest.approx(cx - 0.15) and corners[:, 1].max() == pytest.approx(cy + 0.25)
    timed = World([ground()], late=[replace(box, after_steps=None, after_s=1.5)])
    assert timed.appeared(50, 1.4) == [] and timed.appeared(0, 1.5) == [0]
    top = make_world("mixed_late_box").at(3)
    assert top.height(1.9, 0.1) == pytest.approx(RISE + 0.35)


def test_the_sim_sensor_sees_the_late_box_once_the_robot_has_taken_its_steps():
    sensor = SimSensor("flat_late_box", sensors=("depth",), noise_scale=0.0, seed=1)
    cx, cy, _ = sensor.base.late[0].center(1)

    def box_points() -> int:
        """Points on the box's top over one frame of each camera (ahead, then down at the feet)."""
        pts = np.vstack([np.asarray(sensor.step()["points"]) for _ in sensor.models])
        near = (np.abs(pts[:, 0] - cx) < 0.2) & (np.abs(pts[:, 1] - cy) < 0.3)
        return int((near & (pts[:, 2] > 0.3)).sum())

    sensor.set_feet(_feet_at(0.0))
    sensor.set_feet(_feet_at(0.0))  # robot/feet repeats the stance between steps: no step
    sensor.set_feet(_feet_at(0.2))
    assert sensor.steps == 1 and box_points() == 0 and not sensor.appeared
    sensor.set_feet(_feet_at(0.2))
    sensor.set_feet(_feet_at(0.0))
    assert sensor.steps == 2
    assert box_points() > 100
    assert [a["steps"] for a in sensor.appeared] == [2] and sensor.appeared[0]["center"][1] == pytest.approx(cy, abs=1e-4)


def test_flat_ground_reaches_far_beyond_a_20_m_walk():
    """``footstep walk --goal 20 0 0`` on ``flat`` (issue 28): the ground is there, and seen, at 20 m and past it."""
    w = make_world("flat")
    assert np.all(w.height(np.array([20.0, 24.0, 24.0, 100.0]), np.array([0.0, 6.0, -6.0, 50.0])) == 0.0)
    pts, origin = scan(w, SensorPose(np.array([20.0, 0.0, 1.6]), 0.0), SpinningLidar(noise=0.0))
    far = pts[np.linalg.norm(pts[:, :2] - origin[:2], axis=1) > 10.0]
    bearing = np.degrees(np.arctan2(far[:, 1], far[:, 0] - 20.0)) % 360
    assert np.abs(far[:, 2]).max() < 1e-4 and len(np.unique((bearing // 30).astype(int))) == 12
