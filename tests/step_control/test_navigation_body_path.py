"""Navigation along the body path, over the real planner (its body path stage too) and the real step executor in
one process: stances along a polyline, a dead end that only shows once the robot is in it walked around along
the body path, and a goal the footstep search finds cut off near a dead end's cap not given up while the body path
leads out."""
from __future__ import annotations

import math
import time

import pytest

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose
from common.runtime.zenoh_session import open_session, session_options
from common.sim.solids import ground
from common.sim.worlds import World, _wall, rasterize
from common.walking.body_route import BodyRoute, arc_position, route_candidates
from common.walking.goal_choice import goal_status
from common.walking.navigation_link import BodyPathAnswer, NavigationSettings
from common.walking.walk_driver import Navigator
from common.walking.walk_report import NavigationReport
from common.walking.zenoh_link import ZenohNavigationLink
from services.planner.verdicts.goal_check import check_goals
from tests.step_control.sc_helpers import straight_plan
from tests.step_control.test_navigation_loop import InProcessLink


def test_stances_along_a_polyline_run_from_its_end_back_and_face_along_it():
    path = [Pose.from_xyz_rpy(0, 0, 0), Pose.from_xyz_rpy(1.0, 0, 0), Pose.from_xyz_rpy(1.0, 1.0, 0)]
    end = Pose.from_xyz_rpy(1.0, 1.0, 0.0, yaw=0.7)
    c = route_candidates(path, Pose.from_xyz_rpy(0.2, 0.05, 0), end, 0.25, 0.3, 8.0)
    assert c[0] is end and c[1].x == pytest.approx(1.0) and c[1].y == pytest.approx(0.75)
    assert c[1].yaw == pytest.approx(math.pi / 2) and c[-1].yaw == pytest.approx(0.0)
    assert arc_position(path, c[-1]) >= 0.2 + 0.3 - 1e-9  # no nearer than the minimum advance along the path
    assert arc_position(path, Pose.from_xyz_rpy(1.3, 0.5, 0)) == pytest.approx(1.5)


def walk_and_close(link, settings: NavigationSettings, goal_x: float) -> tuple[NavigationReport, str]:
    """Walk ``link``'s robot to (goal_x, 0) and close the link; the report and what the walk said."""
    lines: list[str] = []
    try:
        rep = Navigator(link, settings, say=lines.append).walk_to(Pose.from_xyz_rpy(goal_x, 0.0, 0.0))
    finally:
        link.close()
    return rep, "\n".join(lines)


def test_a_dead_end_seen_late_is_walked_around_along_the_body_path():
    link = InProcessLink(speed=0.5)
    walls = [_wall(1.8, 0.6, 3.0, 0.6, 0.5), _wall(1.8, -0.6, 3.0, -0.6, 0.5), _wall(3.0, -0.65, 3.0, 0.65, 0.5)]
    link.world = rasterize(World([ground(), *walls], "dead_end", goal=(4.5, 0, 0)), 0.02, (-1.0, 6.0), (-2.5, 2.5))
    rep, text = walk_and_close(link, NavigationSettings(timeout=120, body_path_distance=1.0), 4.5)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    assert rep.body_path_ms and not rep.unreachable, text
    assert rep.max_wait_s < 10.0, text  # not 30 s standing in the dead end (one walk here; two on a loaded machine)


def test_the_zenoh_links_body_path_says_clearly_when_no_planner_answers():
    session = open_session(session_options(mode="peer", namespace="nobody"))
    link = ZenohNavigationLink(session, "nobody")
    try:
        t0 = time.monotonic()
        with pytest.raises(ServiceError) as err:
            link.body_path(straight_plan(2).start, Pose.from_xyz_rpy(5.0, 0.0, 0.0), max_time=0.2)
        took = time.monotonic() - t0
    finally:
        link.close()
        session.close()
    assert err.value.code == ErrorCode.TIMEOUT and "no body path from nobody/planner/body_path" in err.value.message
    assert "is the planner up, with a body path planner in its plugin set?" in err.value.message
    assert took <= 0.2 + 1.0 + 0.5  # never longer than its search time and the slack


class SeeingLink(InProcessLink):
    """The in-process link over a map that shows the whole world at once, whose goal check diagnoses."""

    def _map(self):
        if self._current is None:
            self.version += 1
            self._current = self.world.copy()
            self._current.version = self.version
        return self._current

    def check_goals(self, start, goals, mode, diagnose=False):
        with self.lock:
            terrain = self._map()
        return [(v.ok, v.reason, v.reason_code, v.final) for v in
                check_goals(self.planner, terrain, start, goals, mode, connected=True, diagnose=diagnose)]


def test_a_goal_cut_off_within_the_footstep_region_is_not_given_up_while_the_body_path_leads_out():
    """At the cap of a dead end whose mouth lies outside the footstep search's region round stance and goal, the
    goal check finds the goal cut off for good within that region; the body path, searching the whole map, leads
    back out and round, so the walk does not give the goal up there (it did: long_trail's dead end)."""
    link = SeeingLink(speed=0.5)
    walls = [_wall(0.5, 0.6, 3.5, 0.6, 0.5), _wall(0.5, -0.6, 3.5, -0.6, 0.5), _wall(3.5, -0.65, 3.5, 0.65, 0.5)]
    link.world = rasterize(World([ground(), *walls], "long_dead_end", goal=(4.5, 0, 0)), 0.02, (-1.0, 6.0),
                           (-2.5, 2.5))
    goal, cap = Pose.from_xyz_rpy(4.5, 0.0, 0.0), Pose.from_xyz_rpy(3.0, 0.0, 0.0)
    feet = Feet.from_pose(cap, 0.22)
    try:
        nav = Navigator(link, NavigationSettings(body_path_distance=1.0))
        status = goal_status(link, feet, goal, "3d")
        assert (status.ok, status.reason_code, status.final) == (False, "NO_PATH", True), status
        assert not nav.body_path_leads_there(status, goal), "no body path asked yet"
        ans = nav.route.ask(feet, goal)
        assert ans is not None and ans.found and min(p.x for p in ans.path) < 0.5, ans
        rep = NavigationReport(goal=[goal.x, goal.y, goal.yaw])
        assert nav.body_path_leads_there(status, goal)
        assert not nav._gave_up_unreachable(rep, feet, goal, 10.0, "") and not rep.unreachable
    finally:
        link.close()


class CannedBodyPaths:
    """The body path part of a NavigationLink, answering from a list."""

    def __init__(self, answers: list[BodyPathAnswer]):
        self.answers = answers

    def body_path(self, start, goal, waypoints=(), max_time=0.2) -> BodyPathAnswer:
        return self.answers.pop(0)

    def map_version(self) -> int:
        return 1


def test_a_body_path_out_of_time_keeps_the_last_path_found_to_the_same_target():
    goal = Pose.from_xyz_rpy(5.0, 0.0, 0.0)
    way = [Pose.from_xyz_rpy(0.0, 0.0, 0.0), Pose.from_xyz_rpy(2.0, 1.0, 0.0), goal]
    found = BodyPathAnswer("FOUND", way, terrain_version=3)
    late = BodyPathAnswer("NO_PATH", way[:1], "TIMEOUT", "the body path took longer", terrain_version=4)
    walled = BodyPathAnswer("NO_PATH", way[:2], "ENCLOSED", "the goal is enclosed", terrain_version=5)
    route = BodyRoute(CannedBodyPaths([found, late, late, walled]), NavigationSettings(body_path_distance=1.0))
    feet = Feet.from_pose(way[0], 0.22)
    route.ask(feet, goal)
    assert route.ask(feet, goal).reason_code == "TIMEOUT"
    assert route.path_for(goal) == way and route.no_path(goal) is None
    assert route.ask(feet, Pose.from_xyz_rpy(6.0, 0.0, 0.0)).reason_code == "TIMEOUT"
    assert route.path_for(Pose.from_xyz_rpy(6.0, 0.0, 0.0)) is None, "another target's answer replaces it"
    route.ask(feet, goal)
    assert route.path_for(goal) is None and route.no_path(goal) is walled


class MovedOnceLink(InProcessLink):
    """Step control refuses the first plan as starting from feet the robot has moved since (INVALID_START)."""

    refused = 0

    def execute(self, plan, mode):
        if not self.refused:
            self.refused += 1
            raise ServiceError(ErrorCode.INVALID_START, "the plan starts with the left foot at (0.0, 0.0, 0.0) but "
                                                        "the robot's left foot is at (0.4, 0.0, 0.0)")
        return super().execute(plan, mode)


def test_a_plan_step_control_refuses_for_feet_moved_since_is_planned_again_from_the_feet_now():
    link = MovedOnceLink(speed=0.5)
    rep, text = walk_and_close(link, NavigationSettings(timeout=60, body_path_distance=10.0), 1.0)
    assert link.refused == 1 and "step control refused the plan" in text, text
    assert rep.reached and rep.walks == 1, text


class RecordedBodyPaths(CannedBodyPaths):
    """Canned body paths that record the waypoints each question went through."""

    def __init__(self, answers: list[BodyPathAnswer]):
        super().__init__(answers)
        self.vias: list[list[tuple[float, float]]] = []

    def body_path(self, start, goal, waypoints=(), max_time=0.2) -> BodyPathAnswer:
        self.vias.append([(round(p.x, 2), round(p.y, 2)) for p in waypoints])
        return super().body_path(start, goal, waypoints, max_time)


def test_a_stuck_walk_keeps_its_way_out_of_a_dead_end_while_that_way_stays_open():
    """Out of long_trail's dead end the rolling window drops its cap, and the free body path leads back in: after
    the walk was stuck, each question goes through the way out's point route_horizon ahead while that gives a
    path; once it does not, the free answer is taken and the way out let go."""
    goal = Pose.from_xyz_rpy(30.0, 4.0, 0.0)
    out = [Pose.from_xyz_rpy(x, y, 0.0) for x, y in ((26.0, 5.6), (26.0, 8.0), (20.0, 8.0), (20.0, 0.0),
                                                     (30.0, 0.0))] + [goal]
    back_in = BodyPathAnswer("FOUND", [Pose.from_xyz_rpy(20.0, 6.0, 0.0), Pose.from_xyz_rpy(26.0, 8.0, 0.0), goal],
                             terrain_version=3)
    through = BodyPathAnswer("FOUND", [Pose.from_xyz_rpy(20.0, 6.0, 0.0), Pose.from_xyz_rpy(20.0, 0.0, 0.0), goal],
                             terrain_version=3)
    closed = BodyPathAnswer("NO_PATH", out[:1], "GOAL_BLOCKED", "waypoint 0 is on ground the body cannot cross",
                            terrain_version=4)
    link = RecordedBodyPaths([BodyPathAnswer("FOUND", out, terrain_version=2), through, closed, back_in])
    route = BodyRoute(link, NavigationSettings(body_path_distance=1.0, route_horizon=8.0))
    route.ask(Feet.from_pose(out[0], 0.22), goal, commit=True)
    at_d = Feet.from_pose(Pose.from_xyz_rpy(20.0, 6.0, 0.0), 0.22)  # 10.4 m along the way out
    assert route.ask(at_d, goal) is through and route.path_for(goal) == through.path  # the way out from now
    assert link.vias[1] == [(22.0, 0.0)], link.vias  # 8 m on along the way out: down leg D, not back in
    route.ask(at_d, goal)
    assert link.vias[2:] == [[(21.86, 0.74)], []] and route.path_for(goal) == back_in.path and route.escape is None
