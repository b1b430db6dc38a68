"""NavigateToPose (and PlanFootsteps with ``execute``) through the real services under ``footstep up --ros2``: a ROS
action client (tests/ros2/rospeer.py, rmw_zenoh's wire) sends goals, reads the feedback, cancels and preempts;
step control's own feedback and the robot's feet say what the robot did. Timing tests are serial."""
import functools
import subprocess
import threading
import time

import msgpack
import numpy as np
import pytest

from common.model.codec import unpack_array
from common.model.messages import Feet, Pose
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import open_session, session_options
from services.ros2 import types, wire
from services.terrain.sim_sensor import SimSensor
from tests import polling
from tests.procs import free_port, spawn, stop
from tests.ros2.rospeer import ActionClient, RosPeer
from tests.up_process import assert_none_outlived, start_up, started_pids, wait_running

NS = "r2nav"
DOMAIN = 9
SUCCEEDED, CANCELING, CANCELED, ABORTED = 4, 2, 5, 6


class Robot:
    """step_control's feedback and the robot's feet as they arrive (monotonic times)."""

    def __init__(self, session):
        self.feedback: list[tuple[float, dict]] = []
        self.feet: list[tuple[float, Feet]] = []
        self.raw_feet = None
        self._subs = [session.declare_subscriber(f"{NS}/step_control/feedback", self._on_fb),
                      session.declare_subscriber(f"{NS}/robot/feet", self._on_feet)]

    def _on_fb(self, s):
        self.feedback.append((time.monotonic(), msgpack.unpackb(s.payload.to_bytes())))

    def _on_feet(self, s):
        obj = msgpack.unpackb(s.payload.to_bytes())
        self.raw_feet = obj.get("feet", obj)
        self.feet.append((time.monotonic(), Feet.from_dict(obj.get("feet", obj))))

    def centre(self) -> Pose:
        return self.feet[-1][1].center()

    def first(self, pred, after: float = 0.0):
        """(time, feedback) of the first feedback after ``after`` that ``pred`` accepts, or None."""
        return next(((t, f) for t, f in list(self.feedback) if t >= after and pred(f)), None)

    def step_period(self, walk_id: int) -> float:
        """The longest time between two steps landing in walk ``walk_id`` (what a step takes here)."""
        times, last = [], None
        for t, f in list(self.feedback):
            if f.get("walk_id") == walk_id and f.get("last_performed") != last:
                last = f.get("last_performed")
                times.append(t)
        gaps = np.diff(times)
        return float(gaps.max()) if len(gaps) else 0.0

    def close(self):
        for s in self._subs:
            s.undeclare()


def head_sensors(stop_event, put, peer, robot):
    """The simulated head sensors on the flat world, riding on the robot's feet, published as a driver's
    PointCloud2 at 5 Hz."""
    sensor = SimSensor("flat")
    while not stop_event.is_set():
        if robot.raw_feet is not None:
            sensor.set_feet(robot.raw_feet)
        put(peer.cloud(unpack_array(sensor.step()["points"])))
        stop_event.wait(0.2)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """``footstep up --ros2`` (router, four services, the gateway), flat ground mapped, a ROS node with both action
    clients; yields (endpoint, session, peer, navigate client, plan client, robot, footstep client)."""
    tmp = tmp_path_factory.mktemp("up-nav")
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc, lines = start_up("--ros2", "--ros2-domain", str(DOMAIN), "--listen", ep, "--namespace", NS,
                           "--log-dir", str(tmp / "logs"))
    session = peer = robot = sensors = None
    feeding = threading.Event()
    try:
        wait_running(proc, lines, 120)
        session = open_session(session_options(connect=ep, mode="client", namespace=NS))
        peer = RosPeer(session, DOMAIN)
        client = FootstepClient(session, NS)
        robot = Robot(session)
        put = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
        sensors = threading.Thread(target=head_sensors, args=(feeding, put, peer, robot), daemon=True)
        sensors.start()
        deadline = time.monotonic() + 30
        while client.request("terrain/status", {}, timeout=5.0).get("version", 0) < 1 or not robot.feet:
            assert time.monotonic() < deadline, "no map or no feet"
            time.sleep(0.2)
        nav = ActionClient(peer, "/navigate_to_pose", types.NAVIGATE)
        plan = ActionClient(peer, "/plan_footsteps", types.ACTION)
        time.sleep(0.5)  # the subscriptions reach the gateway
        yield ep, session, peer, nav, plan, robot, client
    finally:
        feeding.set()
        if sensors is not None:
            sensors.join(5.0)
        for x in (robot, peer):
            if x is not None:
                x.close()
        if session is not None:
            session.close()
        rc = stop(proc, timeout=30)
    assert rc == 0, "".join(lines[-40:])
    assert_none_outlived(started_pids("".join(lines)))


def nav_goal(peer, x, y, yaw=0.0, frame="world", tree=""):
    return peer.T[f"{types.NAVIGATE}_Goal"](pose=peer.pose_stamped(x, y, yaw, frame=frame), behavior_tree=tree)


def ahead(robot, dx, dy=0.0):
    c = robot.centre()
    return c.x + dx, c.y + dy


#: Polled every 20 ms: a step takes about 0.6 s, and the tests time what the robot does within one.
wait_until = functools.partial(polling.wait_until, period=0.02)


def at_goal(robot, x, y, tolerance=0.06):
    """The feet centre is within ``tolerance`` of (x, y), once the last feet sample has come (it travels apart from
    the action's status, so it may arrive a few ms after SUCCEEDED)."""
    wait_until(lambda: np.hypot(robot.centre().x - x, robot.centre().y - y) <= tolerance, 1.0,
               f"the feet centre ({robot.centre().x:.3f}, {robot.centre().y:.3f}) within {tolerance} m of the goal "
               f"({x:.3f}, {y:.3f})")


def walking(robot, after, steps=2, left=3):
    """The first feedback after ``after`` of a walk that has performed ``steps`` steps beyond its start and has
    ``left`` more to go (so the walk seen is still the one walking a moment later: navigation may end a walk short
    and start the next)."""
    return robot.first(lambda f: f.get("state") == "ACTIVE" and f.get("last_performed", -1) >= 1 + steps
                       and f.get("queue_last", -1) - f.get("last_performed", -1) >= left, after)


def walking_goal(client, goal, robot, steps=2, what="the robot walking"):
    """Send ``goal`` on the action ``client`` and wait (30 s at most) until the robot walks it (``walking``); the
    goal's id and that feedback."""
    t0 = time.monotonic()
    gid, ok = client.send(goal)
    assert ok
    _, fb = wait_until(lambda: walking(robot, t0, steps), 30, what)
    return gid, fb


def test_navigate_to_pose_is_in_the_graph(stack):
    _, session, _, _, _, _, _ = stack
    tokens = [wire.parse_token(str(r.ok.key_expr)) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**",
                                                                                    timeout=2.0) if r.ok]
    ours = {(t.kind, t.name, t.type_name, t.type_hash) for t in tokens if t.node == "footstep"}
    a, h = "nav2_msgs::action::dds_::NavigateToPose", types.type_hash
    want = {("SS", "/navigate_to_pose/_action/send_goal", f"{a}_SendGoal_", h(f"{types.NAVIGATE}_SendGoal")),
            ("SS", "/navigate_to_pose/_action/get_result", f"{a}_GetResult_", h(f"{types.NAVIGATE}_GetResult")),
            ("SS", "/navigate_to_pose/_action/cancel_goal", "action_msgs::srv::dds_::CancelGoal_", h(types.CANCEL)),
            ("MP", "/navigate_to_pose/_action/feedback", f"{a}_FeedbackMessage_",
             h(f"{types.NAVIGATE}_FeedbackMessage")),
            ("MP", "/navigate_to_pose/_action/status", "action_msgs::msg::dds_::GoalStatusArray_", h(types.STATUS))}
    assert want <= ours


def test_goals_the_gateway_cannot_walk_are_rejected(stack):
    _, _, peer, nav, _, _, _ = stack
    assert not nav.send(nav_goal(peer, 1.0, 0.0, frame="base_link"))[1]
    assert not nav.send(nav_goal(peer, 1.0, 0.0, tree="<root/>"))[1]


def test_a_goal_beyond_the_navigations_reach_ends_aborted_at_once_with_its_reason(stack):
    _, _, peer, nav, _, _, _ = stack
    t0 = time.monotonic()
    gid, ok = nav.send(nav_goal(peer, 2000.0, 0.0))
    assert ok
    status, result = nav.result(gid, timeout=10)
    assert time.monotonic() - t0 < 2.0
    assert status == ABORTED and result.error_code == 204, (status, result.error_code, result.error_msg)
    assert "beyond the navigation's reach" in result.error_msg


@pytest.mark.serial
def test_a_reached_goal_succeeds_only_once_the_robot_stands_there(stack):
    _, _, peer, nav, _, robot, _ = stack
    gx, gy = ahead(robot, 1.2, 0.2)
    t0 = time.monotonic()
    gid, ok = nav.send(nav_goal(peer, gx, gy))
    assert ok
    status, result = nav.result(gid, timeout=60)
    assert status == SUCCEEDED, (status, result.error_code, result.error_msg)
    assert (result.error_code, result.error_msg) == (0, "")
    t_ok = nav.status_time(gid, SUCCEEDED)
    finished = [(t, f) for t, f in robot.feedback if t0 <= t <= t_ok + 1.0 and f.get("state") == "FINISHED"]
    assert finished, "no walk FINISHED"
    fin = min((f for t, f in finished if f["walk_id"] == finished[-1][1]["walk_id"]), key=lambda f: f["seq"])
    # publication times, both wall clock of this machine: step control's feedback stamp, the status's attachment
    ok_at = nav.published_at(gid, SUCCEEDED)
    assert ok_at >= fin["stamp"], "SUCCEEDED was published before the walk FINISHED"
    assert ok_at - fin["stamp"] <= 0.5, f"SUCCEEDED {ok_at - fin['stamp']:.3f} s after FINISHED"
    assert not fin["stopped"]
    at_goal(robot, gx, gy)
    print(f"FINISHED -> SUCCEEDED {1e3 * (ok_at - fin['stamp']):.0f} ms")
    fbs = []
    while not nav.feedback.empty():
        _, m = nav.feedback.get()
        if bytes(m.goal_id.uuid) == gid:
            fbs.append(m.feedback)
    assert len(fbs) >= 3
    assert all(f.current_pose.header.frame_id == "world" for f in fbs)
    times = [f.navigation_time.sec + 1e-9 * f.navigation_time.nanosec for f in fbs]
    assert times == sorted(times) and times[-1] > 0.5
    assert fbs[0].distance_remaining > 1.0 and fbs[-1].distance_remaining < 0.3
    assert max(f.estimated_time_remaining.sec + 1e-9 * f.estimated_time_remaining.nanosec for f in fbs) > 1.0
    assert all(f.number_of_recoveries >= 0 for f in fbs)


@pytest.mark.serial
def test_cancel_stops_the_robot_after_the_step_in_flight(stack):
    _, _, peer, nav, _, robot, _ = stack
    gx, gy = ahead(robot, 3.0)
    gid, fb = walking_goal(nav, nav_goal(peer, gx, gy), robot, 3)
    wid = fb["walk_id"]
    t_cancel = time.monotonic()
    resp = nav.cancel(gid)
    assert resp.return_code == 0 and [bytes(g.goal_id.uuid) for g in resp.goals_canceling] == [gid]
    status, result = nav.result(gid, timeout=30)
    assert status == CANCELED, (status, result.error_msg)
    t_canceled = nav.status_time(gid, CANCELED)
    assert nav.status_time(gid, CANCELING) <= t_canceled
    latency = t_canceled - t_cancel
    period = robot.step_period(wid)
    assert latency <= period + 0.5, f"CANCELED {latency:.2f} s after the cancel; a step takes {period:.2f} s"
    print(f"cancel -> CANCELED {1e3 * latency:.0f} ms (a step: {1e3 * period:.0f} ms)")
    at_cancel = [f for t, f in robot.feedback if t <= t_cancel and f.get("walk_id") == wid][-1]
    end = robot.first(lambda f: f.get("walk_id") == wid and f.get("state") == "FINISHED", t_cancel)
    assert end is not None and end[1]["stopped"], "the walk did not end stopped"
    assert end[1]["last_performed"] - at_cancel["last_performed"] <= 1, "more than the step in flight was walked"
    feet_then = robot.feet[-1][1]
    time.sleep(1.5)
    assert robot.feet[-1][1].to_dict() == feet_then.to_dict(), "the feet still move after CANCELED"
    assert not any(f.get("state") == "ACTIVE" for t, f in robot.feedback if t > t_canceled)
    assert np.hypot(robot.centre().x - gx, robot.centre().y - gy) > 0.5, "cancelled but walked to the goal anyway"


@pytest.mark.serial
def test_a_newer_goal_preempts_the_walking_one(stack):
    _, _, peer, nav, _, robot, _ = stack
    first, fb = walking_goal(nav, nav_goal(peer, *ahead(robot, 3.0)), robot, what="the first goal walking")
    t_second = time.monotonic()
    bx, by = ahead(robot, 0.6, 0.3)
    second, ok = nav.send(nav_goal(peer, bx, by))
    assert ok
    status, result = nav.result(first, timeout=30)
    assert status == ABORTED and "preempted" in result.error_msg, (status, result.error_msg)
    status, result = nav.result(second, timeout=60)
    assert status == SUCCEEDED, (status, result.error_code, result.error_msg)
    at_goal(robot, bx, by)
    # one walk at a time: the first goal's walk ended (stopped) before another began, in step control's own order
    end = robot.first(lambda f: f.get("walk_id") == fb["walk_id"] and f.get("state") == "FINISHED", t_second)
    later = robot.first(lambda f: f.get("walk_id", 0) > fb["walk_id"] and f.get("state") == "ACTIVE", t_second)
    assert end is not None and later is not None and end[1]["stopped"] and end[1]["seq"] < later[1]["seq"]


@pytest.mark.serial
def test_plan_footsteps_with_execute_ends_when_the_robot_stands(stack):
    _, _, peer, _, plan, robot, _ = stack
    T = peer.T

    def goal(x, y):
        return T[f"{types.ACTION}_Goal"](goal=peer.pose_stamped(x, y), start=[], max_planning_time=1.0,
                                         max_expansions=0, execute=True, waypoints=[])

    gx, gy = ahead(robot, -0.8)
    t0 = time.monotonic()
    gid, ok = plan.send(goal(gx, gy))
    assert ok
    status, result = plan.result(gid, timeout=60)
    assert status == SUCCEEDED and result.status == "OK" and result.walk_id >= 1, (status, result.message)
    plan.status_time(gid, SUCCEEDED)
    fin = robot.first(lambda f: f.get("walk_id") == result.walk_id and f.get("state") == "FINISHED", t0)
    ok_at = plan.published_at(gid, SUCCEEDED)
    assert fin is not None and fin[1]["stamp"] <= ok_at <= fin[1]["stamp"] + 0.5
    # cancel: the navigator's ids are what the planner and step control know; the walk stops, CANCELED
    gid, fb = walking_goal(plan, goal(*ahead(robot, 2.5)), robot)
    t_cancel = time.monotonic()
    assert plan.cancel(gid).return_code == 0
    status, result = plan.result(gid, timeout=30)
    assert status == CANCELED, (status, result.status, result.message)
    latency = plan.status_time(gid, CANCELED) - t_cancel
    assert latency <= robot.step_period(fb["walk_id"]) + 0.5
    end = robot.first(lambda f: f.get("walk_id") == fb["walk_id"] and f.get("state") == "FINISHED", t_cancel)
    assert end is not None and end[1]["stopped"]


def test_closing_the_gateway_stops_the_walk_it_started(stack, tmp_path):
    """A second gateway (its own ROS domain) walks the robot; stopping that process stops the walk."""
    ep, session, _, _, _, robot, _ = stack
    domain = DOMAIN + 1
    log = open(tmp_path / "gateway.log", "wb")
    gw = spawn(["-m", "services.ros2", "--connect", ep, "--namespace", NS, "--ros2-domain", str(domain)],
               stdout=log, stderr=subprocess.STDOUT)
    log.close()
    peer = RosPeer(session, domain, name="second_client")
    try:
        nav = ActionClient(peer, "/navigate_to_pose", types.NAVIGATE)
        wait_until(lambda: any((t := wire.parse_token(str(r.ok.key_expr))).kind == "SS" and t.node == "footstep"
                               and t.name == "/navigate_to_pose/_action/send_goal"
                               for r in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=1.0) if r.ok),
                   60, "the second gateway")
        time.sleep(0.5)
        gx, gy = ahead(robot, 3.0)
        gid, fb = walking_goal(nav, nav_goal(peer, gx, gy), robot)
        t_stop = time.monotonic()
        assert stop(gw, timeout=20) == 0
        end = wait_until(lambda: robot.first(lambda f: f.get("walk_id") == fb["walk_id"]
                                             and f.get("state") == "FINISHED", t_stop), 10, "the walk stopped")
        assert end[1]["stopped"]
        assert np.hypot(robot.centre().x - gx, robot.centre().y - gy) > 0.5
        nav.status_time(gid, ABORTED, timeout=0.0)  # the goal was ended before the gateway left
    except AssertionError as e:
        raise AssertionError(f"{e}\n--- the second gateway's log:\n{(tmp_path / 'gateway.log').read_text()[-3000:]}") from e
    finally:
        peer.close()
        stop(gw)
