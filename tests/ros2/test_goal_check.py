"""The goal check (what a goal must be to be planned at all), the frame mapper's choices of origin and transform,
and the TF settings, without Zenoh."""
import numpy as np
import pytest

from common.model import geometry as geo
from common.model.messages import Pose
from common.pluginlib.params import ParameterSet
from services.ros2.frames import FrameMapper, Unresolved, transform_points
from services.ros2.goal_check import GoalLimits, check_goal
from services.ros2.tf_buffer import Transform, TransformBuffer
from services.ros2.tf_config import TfConfig

S = 1_000_000_000
HERE = Pose.from_xyz_rpy(0.0, 0.0, 0.0)


@pytest.mark.parametrize("goal, kind", [
    ((1e12, -1e12), "far off"),
    ((float("nan"), 0.0), "non-finite"),
    ((float("inf"), 0.0), "non-finite"),
    ((2000.0, 0.0), "beyond reach"),
    ((90.0, 90.0), "beyond reach"),
])
def test_goals_that_cannot_be_reached_are_refused_with_their_kind(goal, kind):
    why = check_goal(Pose.from_xyz_rpy(goal[0], goal[1], 0.0), GoalLimits(), HERE)
    assert why is not None and why.kind == kind, why


def test_goals_within_reach_pass_and_the_reach_follows_the_body_path_settings():
    limits = GoalLimits()
    assert limits.reach_ahead() == pytest.approx(996.0)
    assert check_goal(Pose.from_xyz_rpy(900.0, 0.0, 0.0), limits, HERE) is None
    assert check_goal(Pose.from_xyz_rpy(2.0, 0.0, 0.0), limits, None) is None
    assert check_goal(Pose.from_xyz_rpy(2000.0, 0.0, 0.0), limits, None) is None, "no start: the reach is not known"
    small = GoalLimits.from_params(ParameterSet("p", {"body_path": {"cell_size": 0.1, "margin": 2.0,
                                                                    "max_cells": 4000}}))
    assert check_goal(Pose.from_xyz_rpy(12.0, 0.0, 0.0), small, HERE).kind == "beyond reach"
    assert check_goal(Pose.from_xyz_rpy(5.0, 0.0, 0.0), small, HERE) is None
    wp = [Pose.from_xyz_rpy(5.0, 8.0, 0.0)]  # a waypoint widens the body path's search box
    assert "waypoints" in check_goal(Pose.from_xyz_rpy(5.0, 0.0, 0.0), small, HERE, wp)


def test_a_fixed_map_bounds_goals_and_waypoints():
    terrain = ParameterSet("t", {"terrain": {"map": {"mode": "fixed", "x_range": [-4.0, 12.0],
                                                     "y_range": [-6.0, 6.0]}}})
    limits = GoalLimits.from_params(None, terrain)
    assert check_goal(Pose.from_xyz_rpy(11.0, 5.0, 0.0), limits, HERE) is None
    why = check_goal(Pose.from_xyz_rpy(13.0, 0.0, 0.0), limits, HERE)
    assert why.kind == "off the map" and "x -4 to 12 m" in why
    why = check_goal(Pose.from_xyz_rpy(1.0, 0.0, 0.0), limits, HERE, [Pose.from_xyz_rpy(0.0, 7.0, 0.0)])
    assert why.startswith("waypoint 0")
    rolling = ParameterSet("t", {"terrain": {"map": {"mode": "rolling"}}})
    assert GoalLimits.from_params(None, rolling).map_x is None


def mapper(**kw) -> tuple[TransformBuffer, FrameMapper]:
    buf = TransformBuffer()
    buf.set("world", "base_link", 10 * S, Transform.of([1.0, 0.0, 1.0], geo.quat_from_yaw(np.pi / 2)))
    buf.set("world", "base_link", 11 * S, Transform.of([2.0, 0.0, 1.0], geo.quat_from_yaw(np.pi / 2)))
    buf.set("base_link", "lidar_link", 0, Transform.of([0.0, 0.0, 0.5], [0, 0, 0, 1]), static=True)
    return buf, FrameMapper(buf, "world", TfConfig(wait_s=0.05, **kw), sensor_height=1.6)


def test_clouds_get_their_sensor_origin_from_tf_and_the_guess_only_in_the_world_frame():
    _, m = mapper()
    place = m.place_cloud("lidar_link", 10 * S + S // 2, None)
    assert place.origin == pytest.approx([1.5, 0.0, 1.5]) and place.origin_from == "tf"
    pts = transform_points(np.array([[1.0, 0.0, 0.0]], dtype=np.float32), place.transform)
    assert pts.dtype == np.float32 and pts[0] == pytest.approx([1.5, 1.0, 1.5], abs=1e-6)
    guess = m.place_cloud("/world", 0, np.array([0.2, 0.0, 0.0]))
    assert guess.transform is None and guess.origin == pytest.approx([0.2, 0.0, 1.6]) and guess.origin_from == "guess"
    _, m = mapper(sensor_frame="lidar_link")
    assert m.place_cloud("world", 11 * S, None).origin == pytest.approx([2.0, 0.0, 1.5])
    with pytest.raises(Unresolved) as e:
        m.place_cloud("lidar_link", 9 * S, None)
    assert e.value.kind == "TF too old"
    with pytest.raises(Unresolved) as e:
        m.place_cloud("camera", 10 * S, None)
    assert e.value.kind == "no TF"
    with pytest.raises(Unresolved) as e:
        m.place_cloud("lidar_link", 12 * S, None)
    assert e.value.kind == "TF not yet"


def test_goals_are_transformed_at_their_stamp_or_with_the_latest_transform():
    _, m = mapper()
    ahead = Pose.from_xyz_rpy(1.0, 0.0, 0.0)
    at = m.goal_pose("base_link", 10 * S, ahead)
    assert at.position == pytest.approx([1.0, 1.0, 1.0]) and at.yaw == pytest.approx(np.pi / 2)
    late = m.goal_pose("base_link", 30 * S, ahead)  # newer than TF has: the latest transform, not a refusal
    assert late.position == pytest.approx([2.0, 1.0, 1.0])
    assert m.goal_pose("world", 0, ahead) is ahead
    with pytest.raises(Unresolved):
        m.goal_pose("odom", 10 * S, ahead)


def test_tf_settings_are_checked():
    cfg = TfConfig.from_dict({"cache_s": 5.0, "publish": {"parent": "odom", "rate": 5.0}})
    assert (cfg.cache_s, cfg.parent, cfg.rate, cfg.publish) == (5.0, "odom", 5.0, True)
    assert not TfConfig.from_dict({"publish": False}).publish
    for bad in ({"cache_s": 0}, {"wait_s": 60}, {"publish": {"rate": 0}}, {"publish": {"left": "x", "right": "x"}},
                {"nonsense": 1}, {"publish": {"nonsense": 1}}):
        with pytest.raises(ValueError):
            TfConfig.from_dict(bad)
