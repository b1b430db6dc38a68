"""The translation library without Zenoh: configuration checks, PointCloud2 layouts, frames, goals, markers and the
PlanFootsteps action's goal and result."""
import numpy as np
import pytest

from common.model.codec import unpack_array
from services.ros2 import types
from services.ros2.gateway import GatewayConfig, Refused, Translator
from tests.ros2.rospeer import RosMessages


@pytest.fixture(scope="module")
def tr():
    return Translator(GatewayConfig())


@pytest.fixture(scope="module")
def ros():
    return RosMessages()


def test_shipped_config_loads_and_cli_overrides_win():
    cfg = GatewayConfig.load(domain=5, namespace="/humanoid", goal_action="plan")
    assert (cfg.domain, cfg.namespace, cfg.goal_action, cfg.world_frame) == (5, "/humanoid", "plan", "world")
    assert cfg.points_topic == "/points" and cfg.goal_topic == "/goal_pose"
    assert cfg.name(cfg.path_topic) == "/humanoid/footstep_plan" and cfg.name(cfg.points_topic) == "/points"


@pytest.mark.parametrize("bad, match", [
    ({"domain": 300}, "domain"), ({"goal_action": "run"}, "goal_action"), ({"distro": "foxy"}, "distro"),
    ({"node": "a/b"}, "node"), ({"topics": {"goal": "bad name"}}, "valid ROS"), ({"world_frame": ""}, "world_frame"),
    ({"planning_time": 0}, "planning_time"), ({"foot_size": [0.2, 0.1]}, "foot_size"),
])
def test_bad_settings_are_refused_with_their_name(bad, match):
    with pytest.raises(ValueError, match=match):
        GatewayConfig.from_dict({"ros2": bad})


def raw_cloud(ros, columns, dtype, step, row_pad=0, height=1):
    """A PointCloud2 whose rows carry ``row_pad`` bytes after the points."""
    n = len(columns[0])
    rec = np.zeros(n, dtype=np.dtype({"names": ["x", "y", "z"], "formats": [dtype] * 3,
                                      "offsets": [0, np.dtype(dtype).itemsize, 2 * np.dtype(dtype).itemsize],
                                      "itemsize": step}))
    rec["x"], rec["y"], rec["z"] = columns
    width = n // height
    rows = rec.view(np.uint8).reshape(height, width * step)
    data = np.concatenate([rows, np.full((height, row_pad), 0xAB, np.uint8)], axis=1).reshape(-1)
    msg = ros.cloud(np.zeros((1, 3)))
    F = ros.T["sensor_msgs/msg/PointField"]
    code = F.FLOAT64 if dtype == "<f8" else F.FLOAT32
    msg.fields = [F(name=c, offset=i * np.dtype(dtype).itemsize, datatype=code, count=1) for i, c in enumerate("xyz")]
    msg.width, msg.height, msg.point_step, msg.row_step, msg.data = width, height, step, width * step + row_pad, data
    return msg


@pytest.mark.parametrize("dtype, step, row_pad, height", [("<f4", 12, 0, 1), ("<f4", 32, 0, 1), ("<f8", 24, 0, 1),
                                                          ("<f4", 16, 8, 4)])
def test_clouds_of_any_layout_become_world_points(tr, ros, dtype, step, row_pad, height):
    cols = [np.arange(8.0), np.arange(8.0) * 2, np.arange(8.0) - 3]
    msg = raw_cloud(ros, cols, dtype, step, row_pad, height)
    msg = tr.decode(tr.encode(msg, types.POINTS), types.POINTS)  # through CDR, as it arrives
    out = tr.cloud_to_points(msg, np.array([1.0, 2.0, 3.0]), seq=4)
    pts = unpack_array(out["points"])
    assert pts.dtype == np.dtype(dtype) and np.array_equal(pts, np.stack(cols, axis=1).astype(dtype))
    assert out["origin"] == [1.0, 2.0, 3.0] and out["seq"] == 4


def test_bad_clouds_are_refused_with_a_reason(tr, ros):
    good = ros.cloud(np.zeros((4, 3)))
    with pytest.raises(Refused, match="frame 'base_link'"):
        tr.cloud_to_points(ros.cloud(np.zeros((4, 3)), frame="base_link"), np.zeros(3))
    no_z = ros.cloud(np.zeros((4, 3)))
    no_z.fields = no_z.fields[:2]
    with pytest.raises(Refused, match="needs x, y and z"):
        tr.cloud_to_points(no_z, np.zeros(3))
    ints = ros.cloud(np.zeros((4, 3)))
    ints.fields[0].datatype = 5
    with pytest.raises(Refused, match="FLOAT32 or FLOAT64"):
        tr.cloud_to_points(ints, np.zeros(3))
    short = ros.cloud(np.zeros((4, 3)))
    short.width = 40
    with pytest.raises(Refused, match="inconsistent"):
        tr.cloud_to_points(short, np.zeros(3))
    huge = ros.cloud(np.zeros((4, 3)))
    huge.width, huge.height = 2000, 2000
    with pytest.raises(Refused, match="at most"):
        tr.cloud_to_points(huge, np.zeros(3))
    big = ros.cloud(np.zeros((4, 3)))
    big.is_bigendian = True
    with pytest.raises(Refused, match="big-endian"):
        tr.cloud_to_points(big, np.zeros(3))
    with pytest.raises(Refused, match="CDR"):
        tr.decode(b"\x00\x01\x00\x00\x05", types.POINTS)
    assert tr.cloud_to_points(good, np.zeros(3))["points"]["shape"] == [4, 3]


def test_goals_in_another_frame_or_with_a_zero_quaternion_are_refused(tr, ros):
    assert tr.goal_to_request(ros.pose_stamped(1.0, 0.5, 0.3, frame="/world")).goal.position.tolist() == [1.0, 0.5, 0.0]
    with pytest.raises(Refused, match="frame 'map'"):
        tr.goal_to_request(ros.pose_stamped(1.0, 0.0, frame="map"))
    zero = ros.pose_stamped(1.0, 0.0)
    zero.pose.orientation.w = 0.0
    with pytest.raises(Refused, match="quaternion"):
        tr.goal_to_request(zero)
    nan = ros.pose_stamped(float("nan"), 0.0)
    with pytest.raises(Refused, match="non-finite"):
        tr.goal_to_request(nan)


def test_a_body_path_becomes_a_path_of_stance_poses(tr):
    from common.model.messages import Pose
    result = {"status": "NO_PATH", "path": [Pose.from_xyz_rpy(x, 0.5 * x, 0.1, yaw=0.3).to_dict() for x in range(4)]}
    path = tr.decode(tr.encode(tr.body_path_to_path(result, 5_000_000_123), types.PATH), types.PATH)
    got = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in path.poses])
    assert np.allclose(got, [(x, 0.5 * x, 0.1) for x in range(4)])
    assert path.header.frame_id == "world" and (path.header.stamp.sec, path.header.stamp.nanosec) == (5, 123)
    assert path.poses[0].pose.orientation.z == pytest.approx(np.sin(0.15))
    assert GatewayConfig.from_dict({"ros2": {"topics": {"body_path": "bp"}}}).body_path_topic == "bp"


def test_markers_are_coloured_by_risk_and_invalid_steps_are_red(tr):
    pose = {"position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}
    plan = {"steps": [{"index": 2, "foot": {"leg": "left", "pose": pose}, "risk": 0.0},
                      {"index": 3, "foot": {"leg": "right", "pose": pose}, "risk": 0.4},
                      {"index": 4, "foot": {"leg": "left", "pose": pose}, "risk": 0.1, "valid": False}]}
    arr = tr.plan_to_markers(plan, 0)
    colours = [(m.id, round(m.color.r, 2), round(m.color.g, 2)) for m in arr.markers[1:]]
    assert colours == [(2, 0.0, 1.0), (3, 0.4, 0.6), (4, 1.0, 0.0)]
    assert (arr.markers[1].scale.x, arr.markers[1].scale.y) == (0.26, 0.14)


def test_each_swing_path_is_a_line_strip_marker(tr):
    pose = {"position": [0.3, 0.1, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}
    path = [[0.0, 0.1, 0.0], [0.0, 0.1, 0.05], [0.3, 0.1, 0.05], [0.3, 0.1, 0.0]]
    plan = {"steps": [{"index": 0, "foot": {"leg": "left", "pose": pose}, "swing_path": path},
                      {"index": 1, "foot": {"leg": "right", "pose": pose}}]}
    arr = tr.decode(tr.encode(tr.plan_to_markers(plan, 0), types.MARKERS), types.MARKERS)
    M = tr.T["visualization_msgs/msg/Marker"]
    lines = [m for m in arr.markers if m.ns == "swing_paths"]
    assert len(arr.markers) == 4 and len(lines) == 1
    assert lines[0].type == M.LINE_STRIP and lines[0].id == 0 and lines[0].scale.x == pytest.approx(0.01)
    assert np.allclose([[p.x, p.y, p.z] for p in lines[0].points], path)


def test_action_goal_maps_start_feet_and_budget(tr, ros):
    T = ros.T
    F = T["footstep_msgs/msg/Footstep"]
    goal = T[f"{types.ACTION}_Goal"](goal=ros.pose_stamped(1.0, 0.0), start=[], max_planning_time=0.0,
                                     max_expansions=500, execute=False, waypoints=[])
    req = tr.action_goal_to_request(goal, "g1")
    assert (req.id, req.start, req.max_planning_time, req.max_expansions) == ("g1", None, 2.0, 500)
    assert req.waypoints == []
    goal.waypoints = [ros.pose_stamped(0.5, 0.3), ros.pose_stamped(0.8, -0.2)]
    req = tr.action_goal_to_request(goal, "g1w")
    assert [(round(p.x, 3), round(p.y, 3)) for p in req.waypoints] == [(0.5, 0.3), (0.8, -0.2)]
    goal.waypoints = [ros.pose_stamped(0.5, 0.3, frame="map")]
    with pytest.raises(Refused, match="waypoint 0 is in frame 'map'"):
        tr.action_goal_to_request(goal, "g1x")
    goal.waypoints = []
    pose = ros.pose_stamped(0.0, 0.11).pose
    feet = [F(index=0, leg=F.LEFT, pose=pose, swing_height=0.0, step_duration=0.0, cost=0.0, risk=0.0, valid=True),
            F(index=1, leg=F.RIGHT, pose=ros.pose_stamped(0.0, -0.11).pose, swing_height=0.0, step_duration=0.0,
              cost=0.0, risk=0.0, valid=True)]
    goal.start, goal.max_planning_time = feet, 0.5
    req = tr.action_goal_to_request(goal, "g2")
    assert req.start.left.pose.position.tolist() == [0.0, 0.11, 0.0] and req.max_planning_time == 0.5
    goal.start = feet[:1]
    with pytest.raises(Refused, match="LEFT and one RIGHT"):
        tr.action_goal_to_request(goal, "g3")
    goal.start, goal.max_planning_time = [], -1.0
    with pytest.raises(Refused, match="max_planning_time"):
        tr.action_goal_to_request(goal, "g4")


def test_action_result_of_a_failed_plan_says_why(tr):
    r = tr.action_result({"ok": False, "status": "NO_SOLUTION", "message": "blocked", "stats": {}})
    assert (r.status, r.message, list(r.steps), r.walk_id) == ("NO_SOLUTION", "blocked", [], -1)
    r = tr.action_result(None, ("TIMEOUT", "no reply"))
    assert (r.status, r.message) == ("TIMEOUT", "no reply")
