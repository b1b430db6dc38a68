"""NavigateToPose's goals without Zenoh: what a goal may be, and which status, error code and message each way a
walk ends gives (the walks themselves are tested end to end in test_navigate_e2e.py)."""
import pytest

from common.model.messages import Pose
from services.ros2 import types
from services.ros2.action import ABORTED, CANCELED, SUCCEEDED
from services.ros2.gateway import GatewayConfig, Refused, Translator
from services.ros2.navigate_action import NavigateToPoseGoals, duration
from services.ros2.walking import WalkOutcome
from tests.ros2.rospeer import RosMessages


@pytest.fixture(scope="module")
def goals():
    tr = Translator(GatewayConfig())
    return NavigateToPoseGoals(tr, None, lambda msg: tr.goal_to_request(msg).goal)


def test_a_goal_is_a_pose_in_the_world_frame_and_no_behavior_tree(goals):
    ros = RosMessages()
    G = ros.T[f"{types.NAVIGATE}_Goal"]
    pose = goals.accept(G(pose=ros.pose_stamped(2.0, 1.0, 0.5), behavior_tree=""), bytes(16))
    assert (pose.x, pose.y) == pytest.approx((2.0, 1.0)) and pose.yaw == pytest.approx(0.5)
    with pytest.raises(Refused, match="behavior"):
        goals.accept(G(pose=ros.pose_stamped(2.0, 1.0), behavior_tree="navigate.xml"), bytes(16))
    with pytest.raises(Refused, match="frame"):
        goals.accept(G(pose=ros.pose_stamped(2.0, 1.0, frame="base_link"), behavior_tree=""), bytes(16))


@pytest.mark.parametrize("outcome, status, code, words", [
    (WalkOutcome("REACHED"), SUCCEEDED, 0, ""),
    (WalkOutcome("CANCELED", "canceled 1.20 m from the goal", "CANCELED"), CANCELED, 0, "canceled"),
    (WalkOutcome("PREEMPTED", code="PREEMPTED"), ABORTED, 9000, "preempted"),
    (WalkOutcome("CLOSED", code="CLOSED"), ABORTED, 9000, "gateway stopped"),
    (WalkOutcome("FAILED", "the goal cannot be reached (WALLED_OFF)", "UNREACHABLE"), ABORTED, 208, "WALLED_OFF"),
    (WalkOutcome("FAILED", "no stance ahead", "NO_PLAN"), ABORTED, 208, "no stance"),
    (WalkOutcome("FAILED", "walk 3 FAILED: step 5 timed out", "WALK_FAILED"), ABORTED, 100, "timed out"),
    (WalkOutcome("FAILED", "navigation timed out", "TIMEOUT"), ABORTED, 9003, "TIMEOUT"),
    (WalkOutcome("FAILED", "ValueError: x", "INTERNAL"), ABORTED, 9000, "ValueError"),
    (None, ABORTED, 9000, "did not end"),
])
def test_each_end_of_a_walk_has_its_status_and_error(goals, outcome, status, code, words):
    got, result = goals.ending(outcome)
    assert (got, result.error_code) == (status, code)
    assert words in result.error_msg
    if status == SUCCEEDED:
        assert result.error_msg == ""


def test_durations_are_whole_nanoseconds_and_never_negative(goals):
    d = duration(goals.T, 1.25)
    assert (d.sec, d.nanosec) == (1, 250_000_000)
    d = duration(goals.T, -3.0)
    assert (d.sec, d.nanosec) == (0, 0)


def test_humble_results_are_empty():
    tr = Translator(GatewayConfig(distro="humble"))
    h = NavigateToPoseGoals(tr, None, lambda msg: Pose())
    assert h.ending(WalkOutcome("PREEMPTED"))[0] == ABORTED
    assert type(h.result(208, "x").result).__name__.endswith("Empty")
