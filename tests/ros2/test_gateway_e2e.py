"""The gateway end to end under ``footstep up --ros2`` (a real router, params, terrain, planner, step_control): a ROS node
(tests/ros2/rospeer.py, speaking rmw_zenoh's wire format) feeds simulated lidar scans as PointCloud2, sends a goal
the way RViz does, and sees the robot walk, the Path and the latched MarkerArray, the walk state, the graph tokens,
and the PlanFootsteps action; samples without an attachment or in another frame are dropped and counted."""
import json
import time

import msgpack
import numpy as np
import pytest

from common.model.codec import unpack_array
from common.model.messages import Pose
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from services.ros2 import types, wire
from services.terrain.sim_sensor import SimSensor
from tests.polling import wait_until
from tests.procs import free_port, stop
from tests.ros2.rospeer import RosPeer
from tests.up_process import assert_none_outlived, start_up, started_pids, wait_running

NS = "r2e2e"
DOMAIN = 7


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """``footstep up --ros2`` on a free port (router, params, terrain, planner, step_control, the gateway)."""
    tmp = tmp_path_factory.mktemp("up-ros2")
    ep = f"tcp/127.0.0.1:{free_port()}"
    # no --state-dir: the services keep their state under the test session's own FOOTSTEP_STATE_DIR
    # (tests/procs.py), which holds the planner's prebuilt step tables; without them its start can outlast the
    # launcher's 60 s wait on a loaded machine
    proc, lines = start_up("--ros2", "--ros2-domain", str(DOMAIN), "--listen", ep, "--namespace", NS,
                           "--log-dir", str(tmp / "logs"))
    session = None
    try:
        wait_running(proc, lines, 120)
        session = open_session(session_options(connect=ep, mode="client", namespace=NS))
        peer = RosPeer(session, DOMAIN)
        yield session, peer, FootstepClient(session, NS), lines, tmp
        peer.close()
    finally:
        if session is not None:
            session.close()
        rc = stop(proc, timeout=30)
    assert rc == 0, "".join(lines)
    assert_none_outlived(started_pids("".join(lines)))


def gateway_status(client):
    return client.request("ros2/status", {}, timeout=5.0)


def feed_scans(peer, client, count=8):
    """The simulated head sensors' scans of the flat world (lidar and depth cameras, the one looking down sees the
    ground under the feet), published as PointCloud2 the way a driver does; until the terrain has a map."""
    sensor = SimSensor("flat")
    put = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
    for _ in range(count):
        msg = sensor.step()
        put(peer.cloud(unpack_array(msg["points"])))
        time.sleep(0.15)
    return wait_until(lambda: client.request("terrain/status", {}, timeout=5.0).get("version", 0) > 0, 20,
                    "a terrain map from the PointCloud2 scans")


def test_graph_tokens_parse_by_rmw_zenohs_rules(stack):
    session, _, _, lines, tmp = stack
    assert "up: params, terrain, planner, step_control, ros2" in "".join(lines), "".join(lines)
    assert f"domain {DOMAIN}" in (tmp / "logs" / "ros2.log").read_text()
    tokens = wait_until(lambda: [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**",
                                                                                     timeout=2.0) if r.ok], 10, "tokens")
    parsed = [wire.parse_token(t) for t in tokens]  # raises on any that rmw_zenoh would drop
    ours = [t for t in parsed if t.node == "footstep"]
    assert sum(t.kind == "NN" for t in ours) == 1
    got = {(t.kind, t.name, t.type_name) for t in ours if t.kind != "NN"}
    a = "footstep_msgs::action::dds_::PlanFootsteps"
    assert {("MS", "/points", "sensor_msgs::msg::dds_::PointCloud2_"),
            ("MS", "/goal_pose", "geometry_msgs::msg::dds_::PoseStamped_"),
            ("MP", "/footstep_plan", "nav_msgs::msg::dds_::Path_"),
            ("MP", "/footstep_body_path", "nav_msgs::msg::dds_::Path_"),
            ("MP", "/footstep_markers", "visualization_msgs::msg::dds_::MarkerArray_"),
            ("MP", "/footstep_walk_state", "std_msgs::msg::dds_::String_"),
            ("SS", "/plan_footsteps/_action/send_goal", f"{a}_SendGoal_"),
            ("SS", "/plan_footsteps/_action/get_result", f"{a}_GetResult_"),
            ("SS", "/plan_footsteps/_action/cancel_goal", "action_msgs::srv::dds_::CancelGoal_"),
            ("MP", "/plan_footsteps/_action/feedback", f"{a}_FeedbackMessage_"),
            ("MP", "/plan_footsteps/_action/status", "action_msgs::msg::dds_::GoalStatusArray_")} <= got
    markers = next(t for t in ours if t.name == "/footstep_markers")
    assert markers.qos == wire.QOS_LATCHED and markers.type_hash == types.type_hash(types.MARKERS)


def test_samples_without_attachment_or_in_another_frame_are_dropped_and_counted(stack):
    _, peer, client, _, _ = stack
    goal = peer.publisher("/goal_pose", types.POSE)
    before = gateway_status(client)
    goal(peer.pose_stamped(1.0, 0.0), attach=False)
    peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)(peer.cloud(np.zeros((10, 3)), frame="base_link"))
    after = wait_until(lambda: (s := gateway_status(client))["dropped"].get("clouds refused") and s, 10, "refused cloud")
    dropped = after["dropped"]
    assert dropped.get("/goal_pose: dropped (no valid attachment)", 0) == \
        before["dropped"].get("/goal_pose: dropped (no valid attachment)", 0) + 1
    assert after["goals"] == before["goals"], "a sample without attachment must not plan"
    assert dropped["clouds refused"] >= 1


def test_a_goal_from_rviz_plans_publishes_and_walks(stack):
    session, peer, client, _, _ = stack
    feed_scans(peer, client)
    paths = peer.subscription("/footstep_plan", types.PATH)
    state = peer.subscription("/footstep_walk_state", types.STRING)
    feedback = []
    sub = session.declare_subscriber(f"{NS}/step_control/feedback",
                                     lambda s: feedback.append(msgpack.unpackb(s.payload.to_bytes())))
    try:
        time.sleep(0.3)  # let the subscriptions reach the gateway
        peer.publisher("/goal_pose", types.POSE)(peer.pose_stamped(1.0, 0.0))
        att, path = paths.get(timeout=30)
        assert att.sequence >= 1 and len(att.gid) == 16
        assert len(path.poses) >= 4 and all(p.header.frame_id == "world" for p in path.poses)
        last = path.poses[-1].pose.position
        assert abs(last.x - 1.0) < 0.2 and abs(last.y) < 0.3
        wait_until(lambda: any(f.get("state") == "FINISHED" and f.get("walk_id") for f in feedback), 30, "walk FINISHED")
        states = []
        wait_until(lambda: (states.append(json.loads(state.get(timeout=5)[1].data)) or
                          states[-1]["state"] == "FINISHED"), 20, "walk state FINISHED on the ROS topic")
        timing = gateway_status(client)["last_goal"]
        assert timing["ok"] and timing["walk_id"] >= 1, timing
        # a late RViz (transient local) still gets the last plan's markers
        late = RosPeer(session, DOMAIN, name="late_rviz")
        try:
            markers = late.subscription("/footstep_markers", types.MARKERS, wire.QOS_LATCHED)
            _, arr = markers.get(timeout=10)
        finally:
            late.close()
        boxes = [m for m in arr.markers if m.action == 0 and m.type == 1]  # a CUBE per step
        swings = [m for m in arr.markers if m.action == 0 and m.type == 4]  # a LINE_STRIP per planned swing
        assert arr.markers[0].action == 3, "the first marker clears the previous plan"
        assert len(boxes) == len(path.poses) and len(boxes) + len(swings) == len(arr.markers) - 1
        assert swings and all(len(m.points) >= 2 for m in swings)
        assert all(m.header.frame_id == "world" and 0 <= m.color.r <= 1 for m in boxes)
        assert {m.text for m in boxes} == {"left", "right"}
    finally:
        sub.undeclare()


def test_a_body_path_goes_out_as_a_path_of_its_own(stack):
    """Every body path the planner answers is forwarded as a latched nav_msgs/Path on its own topic; the footstep
    plan's topic stays quiet."""
    _, peer, client, _, _ = stack
    bodies = peer.subscription("/footstep_body_path", types.PATH, wire.QOS_LATCHED)
    plans = peer.subscription("/footstep_plan", types.PATH)
    time.sleep(0.3)
    out = client.request("planner/body_path", {"start": Pose.from_xyz_rpy(0.0, 0.0, 0.0).to_dict(),
                                               "goal": Pose.from_xyz_rpy(6.0, 1.0, 0.0).to_dict()})
    assert out["status"] == "FOUND", out
    _, path = bodies.get(timeout=10)
    assert len(path.poses) == len(out["path"]) and all(p.header.frame_id == "world" for p in path.poses)
    end = path.poses[-1].pose.position
    assert (end.x, end.y) == pytest.approx((6.0, 1.0), abs=1e-6)
    assert plans.empty(), "a body path is not a footstep plan"
    assert gateway_status(client)["body_paths_published"] >= 1


def test_plan_footsteps_action(stack):
    _, peer, client, _, _ = stack
    T = peer.T
    a = types.ACTION
    send = peer.client("/plan_footsteps/_action/send_goal", f"{a}_SendGoal")
    result = peer.client("/plan_footsteps/_action/get_result", f"{a}_GetResult")
    feedback = peer.subscription("/plan_footsteps/_action/feedback", f"{a}_FeedbackMessage")
    uuid = T["unique_identifier_msgs/msg/UUID"](uuid=np.arange(16, dtype=np.uint8))
    goal = T[f"{a}_Goal"](goal=peer.pose_stamped(0.8, 0.2), start=[], max_planning_time=1.0, max_expansions=0,
                          execute=False, waypoints=[])
    sent_att, resp, reply_att = send(T[f"{a}_SendGoal_Request"](goal_id=uuid, goal=goal))
    assert resp.accepted
    assert (reply_att.sequence, reply_att.gid) == (sent_att.sequence, sent_att.gid), "the reply echoes the request"
    _, res, _ = result(T[f"{a}_GetResult_Request"](goal_id=uuid), timeout=30)
    assert res.status == 4, (res.status, res.result.status, res.result.message)  # SUCCEEDED
    r = res.result
    assert r.status == "OK" and len(r.steps) >= 3 and r.cost > 0 and r.walk_id == -1
    end = Pose.from_dict({"position": [r.steps[-1].pose.position.x, r.steps[-1].pose.position.y, 0.0]})
    assert abs(end.x - 0.8) < 0.25
    assert not feedback.empty(), "the planner's progress reaches the action's feedback topic"
    # a goal in another frame is rejected, and an unknown goal id has status UNKNOWN
    bad = T[f"{a}_Goal"](goal=peer.pose_stamped(0.8, 0.0, frame="map"), start=[], max_planning_time=1.0,
                         max_expansions=0, execute=False, waypoints=[])
    uuid2 = T["unique_identifier_msgs/msg/UUID"](uuid=np.full(16, 9, dtype=np.uint8))
    assert not send(T[f"{a}_SendGoal_Request"](goal_id=uuid2, goal=bad))[1].accepted
    assert result(T[f"{a}_GetResult_Request"](goal_id=uuid2))[1].status == 0
    # cancelling: a finished goal is terminated, an unknown one unknown (CancelGoal's return codes)
    cancel = peer.client("/plan_footsteps/_action/cancel_goal", types.CANCEL)
    info = T["action_msgs/msg/GoalInfo"]
    zero = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    assert cancel(T[f"{types.CANCEL}_Request"](goal_info=info(goal_id=uuid, stamp=zero)))[1].return_code == 3
    assert cancel(T[f"{types.CANCEL}_Request"](goal_info=info(goal_id=uuid2, stamp=zero)))[1].return_code == 2
    # a late action client reads the goal's final status from the latched status topic
    late = RosPeer(peer.session, DOMAIN, name="late_action_client")
    try:
        _, statuses = late.subscription("/plan_footsteps/_action/status", types.STATUS, wire.QOS_LATCHED).get(timeout=10)
    finally:
        late.close()
    mine = [st for st in statuses.status_list if bytes(st.goal_info.goal_id.uuid) == bytes(range(16))]
    assert [st.status for st in mine] == [4]
