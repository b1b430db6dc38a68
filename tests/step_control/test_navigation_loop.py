"""The navigation loop over the real planner and the real step executor, in one process: a map that grows with
the robot's walk, replans stitched at unsent pivots, and a replan slower than the queue makes the robot wait
standing (one walk), never run dry."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.pluginlib.params import ParameterSet
from common.sim.worlds import make_world, rasterize
from common.terrain.terrain_map import ElevationMap
from common.walking.goal_choice import candidates, stance_after
from common.walking.navigation_link import BodyPathAnswer, NavigationSettings, PlanOutcome
from common.walking.reachability import ReachabilityModel
from common.walking.walk_clock import WalkClock
from common.walking.walk_driver import Navigator
from services.planner import plan_checks
from services.planner.planner import Planner
from services.planner.route import body_path_reply
from services.planner.verdicts.goal_check import check_goals
from services.step_control.controller_plugins import SimulatedWalkingController
from services.step_control.executor_params import ExecutorParams
from services.step_control.state_machine import StepExecutor
from tests.step_control.sc_helpers import straight_plan

SIGHT = 1.6  # m of ground mapped ahead of the robot's feet


class InProcessLink:
    """A NavigationLink over a Planner and a StepExecutor; the map is known up to SIGHT ahead of the robot."""

    def __init__(self, speed: float, replan_delay: float = 0.0, controller: SimulatedWalkingController | None = None,
                 map_checks: bool = False, slow_unless_held: bool = False):
        self.params = parameter_sets()["default"]
        self.planner = Planner()
        self.planner.load(self.params)
        self.world = rasterize(make_world("flat"), 0.02, (-1.0, 6.0), (-1.5, 1.5))
        self.map_checks = map_checks
        # the planner shares this process (and its GIL) with the simulated controller: on a loaded machine a long
        # plan can hold a step's report past the default 0.5 s of margin, which is not what these tests judge
        self.ex = StepExecutor(ExecutorParams(start_tolerance=0.05, timeout_margin=2.0),
                               plan_check=self._check if map_checks else None)
        sim = controller or SimulatedWalkingController("sim")
        if controller is None:
            sim.initialize(ParameterSet("t", {"simulation": {"speed_factor": speed}}))
        self.ex.set_controller(sim)
        self.replan_delay = replan_delay
        self.slow_unless_held = slow_unless_held  # delay only replans asked while step control holds no step
        self.cancels = 0
        self.horizon = -1.0
        self.version = 0
        self._seq = -1
        self.reports: list[dict] = []
        self._current = None
        self.lock = threading.Lock()

    def _map(self):
        """The world as mapped so far: a new map (own id) each time the horizon moves 0.2 m."""
        x = float(self.ex.feet().center().x)
        if x + SIGHT > self.horizon + 0.2 or self._current is None:
            self.horizon = x + SIGHT
            self.version += 1
            w = self.world
            rows, cols = np.mgrid[0:w.shape[0], 0:w.shape[1]]
            cx, _ = w.cell_centers(rows, cols)
            hidden = cx > self.horizon
            height, normal, var = w.height.copy(), w.normal.copy(), w.variance.copy()
            height[hidden], normal[hidden], var[hidden] = np.nan, np.nan, np.nan
            self._current = ElevationMap(w.resolution, w.origin, height, normal, var, w.stamp.copy())
            self._current.version = self.version
            if self.map_checks:
                self.ex.note_terrain("m", self.version)
        return self._current

    def _check(self, plan: StepPlan, version: int) -> tuple[int, dict[int, str]]:
        """Step control's check of queued steps: the planner's own update_plan on the newest map."""
        with self.lock:
            terrain = self._map()
        res = plan_checks.update_plan(plan, terrain, self.params, ["validity"], planner=self.planner)
        return terrain.version, {int(k): v for k, v in res["messages"].items() if int(k) >= 0}

    def put_box(self, x0: float, x1: float, y0: float, y1: float, height: float) -> None:
        """A box appears on the ground from now on (the next map version shows it)."""
        with self.lock:
            w = self.world
            rows, cols = np.mgrid[0:w.shape[0], 0:w.shape[1]]
            cx, cy = w.cell_centers(rows, cols)
            inside = (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
            w.height[inside] = height
            self._current = None

    def feet(self) -> Feet:
        return self.ex.feet()

    def feedback(self, timeout: float):
        try:
            fb = self.ex.wait_for(lambda f: f.seq > self._seq, timeout)
        except TimeoutError:
            return None
        self._seq = fb.seq
        return fb.to_dict()

    def map_version(self) -> int:
        with self.lock:
            self._map()
            return self.version

    def check_goals(self, start, goals, mode, diagnose=False):  # the in-process link cannot diagnose
        with self.lock:
            terrain = self._map()
        return [(v.ok, v.reason) for v in check_goals(self.planner, terrain, start, goals, mode, connected=True)]

    def plan(self, start, goal, first_leg, budget, first_solution_only, mode) -> PlanOutcome:
        with self.lock:
            terrain = self._map()
        t0 = time.monotonic()
        if first_solution_only and self.replan_delay and not (self.slow_unless_held and self.ex.feedback().hold):
            time.sleep(self.replan_delay)  # a replan far slower than the walk
        res = self.planner.plan(StepPlanRequest(goal=goal, start=start, start_foot=first_leg, mode=mode,
                                                max_planning_time=budget, first_solution_only=first_solution_only),
                                terrain)
        t = time.monotonic() - t0
        if res.ok:
            return PlanOutcome(res.plan, stats=res.stats, round_trip_s=t)
        return PlanOutcome(None, res.status.value, res.message, res.stats, round_trip_s=t)

    def cancel_plans(self) -> None:  # an in-process plan runs to its end: counted only
        self.cancels += 1

    def reachability(self, plan: StepPlan) -> ReachabilityModel:
        return ReachabilityModel.from_params(self.params)

    def body_path(self, start, goal, waypoints=(), max_time=0.2) -> BodyPathAnswer:
        with self.lock:
            terrain = self._map()
        t0 = time.monotonic()
        reply = body_path_reply({"start": start.to_dict(), "goal": goal.to_dict(), "max_time": max_time,
                                 "waypoints": [p.to_dict() for p in waypoints]}, self.planner, terrain, start)
        return BodyPathAnswer.from_dict(reply, time.monotonic() - t0)

    def body_path_distance(self) -> float:
        return float(self.params.get("body_path/min_distance", 3.0))

    def execute(self, plan: StepPlan, mode: str) -> dict:
        return self.ex.execute(plan, mode)

    def command(self, command: str) -> dict:
        return getattr(self.ex, command)()

    def report(self, progress: dict) -> None:
        self.reports.append(progress)

    def close(self) -> None:
        self.ex.close()


def test_candidates_run_from_the_goal_back_to_the_minimum_advance():
    c = candidates(Pose.from_xyz_rpy(0, 0, 0), Pose.from_xyz_rpy(1.0, 0, 0, yaw=0.3), 0.1, 0.3)
    assert c[0].x == pytest.approx(1.0) and c[-1].x == pytest.approx(0.3) and len(c) == 8
    assert all(p.yaw == pytest.approx(0.3) for p in c)


def test_stance_after_a_step_takes_the_other_foot_from_before_it():
    plan = straight_plan(4)
    steps = {s.index: s for s in plan.steps}
    st = stance_after(steps, 2, plan.start)
    assert st.left.pose.x == pytest.approx(0.75) and st.right.pose.x == pytest.approx(0.5)
    st0 = stance_after(steps, 0, plan.start)
    assert st0.right.pose.x == pytest.approx(0.0)


def test_clock_counts_the_time_until_a_queued_step_is_sent():
    steps = {s.index: s for s in straight_plan(6, duration=1.0).steps}
    clock = WalkClock(initial_ratio=0.5)
    fb = {"state": "ACTIVE", "first_changeable": 3, "last_performed": 1}
    clock.observe(fb, steps, now=10.0)  # step 2 seen in flight at t = 10
    assert clock.until_sent(3, fb, steps, 10.2) == pytest.approx(0.3)   # what is left of step 2
    assert clock.until_sent(5, fb, steps, 10.2) == pytest.approx(1.3)   # + steps 3 and 4
    assert clock.until_sent(2, fb, steps, 10.2) < 0                    # already sent
    assert clock.until_sent(4, dict(fb, pause_requested=True), steps, 10.2) == float("inf")


def test_walks_to_a_goal_beyond_sight_in_one_walk(link_factory):
    link = link_factory(speed=0.3)
    lines: list[str] = []
    rep = Navigator(link, NavigationSettings(timeout=90), say=lines.append).walk_to(Pose.from_xyz_rpy(4.0, 0, 0))
    text = "\n".join(lines)
    assert rep.reached and rep.goal_error_m <= 0.05, text
    assert "short of the goal" in lines[0], text
    assert rep.walks == 1 and rep.stitched >= 1 and rep.refused == 0 and rep.failed == 0, text
    assert link.reports[-1]["state"] == "REACHED" and link.reports[-1]["stitched"] == rep.stitched


def test_a_replan_slower_than_the_queue_makes_the_robot_wait_standing_not_stop(link_factory):
    link = link_factory(speed=0.1, replan_delay=1.0)
    lines: list[str] = []
    rep = Navigator(link, NavigationSettings(timeout=120), say=lines.append).walk_to(Pose.from_xyz_rpy(4.0, 0, 0))
    text = "\n".join(lines)
    assert rep.reached, text
    assert rep.walks == 1, text                       # never ran dry: paused, stitched, resumed
    assert rep.waits >= 1 and rep.wait_s > 0.3, text  # and said it waited
    assert "waiting standing" in text and rep.refused == 0, text


def test_a_goal_the_planner_never_connects_ends_saying_why_once(link_factory):
    """Stances ahead are accepted, yet no plan reaches one (a stance the robot's reach cannot make): the robot
    stays standing, the same failure is reported once however often it is retried, and the end says why."""
    link = link_factory(speed=0.3)

    def no_plan(start, goal, *args) -> PlanOutcome:
        return PlanOutcome(None, "NO_SOLUTION", "no sequence of valid steps reaches the goal")
    link.plan = no_plan
    lines: list[str] = []
    rep = Navigator(link, NavigationSettings(timeout=30, max_wait=1.5), say=lines.append).walk_to(
        Pose.from_xyz_rpy(1.0, 0, 0))
    text = "\n".join(lines)
    assert not rep.reached and rep.walks == 0, text
    assert sum(x.startswith("planning to (1.00, 0.00) failed: NO_SOLUTION") for x in lines) == 1, text
    assert "no plan from here to a stance ahead within 1.5 s (last: planning to (1.00, 0.00) failed" in text, text


@pytest.mark.serial  # times a walk of the simulated robot: flaky under the parallel pass's load
def test_a_robot_standing_on_an_obstacle_ends_the_walk_at_once_saying_why(link_factory):
    """A box appears under the robot's feet and over the steps ahead: step control holds the steps the map rejects,
    every replan from where the robot stands is refused (INVALID_START), and the walk ends within twice the
    planning budget saying so, instead of retrying until the navigation's timeout."""
    link = link_factory(speed=0.3, map_checks=True)
    cfg = NavigationSettings(timeout=40)
    lines: list[str] = []
    out: dict = {}
    nav = threading.Thread(target=lambda: out.update(rep=Navigator(link, cfg, say=lines.append).walk_to(
        Pose.from_xyz_rpy(4.0, 0, 0))), daemon=True)
    nav.start()
    link.ex.wait_for(lambda f: f.last_performed >= 3, 30)
    x = link.ex.feet().center().x
    link.put_box(x - 0.3, x + 0.9, -0.5, 0.5, 0.35)
    t_box = time.monotonic()
    nav.join(cfg.timeout)
    ended_s = time.monotonic() - t_box
    rep, text = out["rep"], "\n".join(lines)
    assert not rep.reached and rep.unreachable == "INVALID_START", text
    assert ended_s < 2 * cfg.first_budget, text
    assert "the robot stands where the map says it cannot" in text and "inside an obstacle" in text, text


def test_a_replan_that_finds_no_farther_stance_never_leaves_the_robot_standing_for_long(link_factory):
    """Once walking, the goal check accepts no stance ahead any more and takes its time saying so: a robot paused
    for such a replan walks on with its queue at once, stands before the queue's last step (or at its end, when
    the pause comes after the last step was sent) for ``max_hold`` at most, and every pause says why; it never
    stands until ``max_wait``."""
    link = link_factory(speed=0.3)
    cfg = NavigationSettings(timeout=60, max_wait=4.0, max_hold=1.0)
    real_check = link.check_goals
    walking = threading.Event()

    def refusing(start, goals, mode, diagnose=False):
        if not walking.is_set():
            return real_check(start, goals, mode, diagnose)
        time.sleep(0.35)  # a slow answer: the robot reaches the replan's pivot first and stands
        return [(False, "unknown terrain under the goal")] * len(goals)
    link.check_goals = refusing
    lines: list[str] = []

    def said(text: str) -> None:
        lines.append(text)
        if text.startswith("walking: walk 1"):
            walking.set()
    rep = Navigator(link, cfg, say=said).walk_to(Pose.from_xyz_rpy(4.0, 0, 0))
    text = "\n".join(lines)
    assert not rep.reached, text
    assert rep.waits >= 1 and rep.max_wait_s <= cfg.max_hold + 0.5, text
    assert "found no stance farther than the plan's end" in text, text
    # it stands before the queue's last step for max_hold, or, when the pause comes after that step was sent, at
    # the walk's end: either way not until max_wait
    assert ("no replan brought a stance farther than the plan's end within 1 s" in text
            or "every step is sent: the walk ends at its last step" in text), text


def test_a_held_step_drops_a_running_replan_that_keeps_it(link_factory):
    """Every foot lands 7 cm to its own left, so step control holds the next step after each right landing. A
    replan for the grown map, from a later pivot and slow, must not keep the held robot standing: it is dropped
    (and cancelled) and the replan for the hold starts at once."""
    sim = SimulatedWalkingController("sim")
    sim.initialize(ParameterSet("t", {"simulation": {"speed_factor": 0.3, "landing": {"bias": [0.0, 0.07, 0.0, 0.0]}}}))
    cfg = NavigationSettings(timeout=12)  # the walk need not end: it only has to meet holds
    link = link_factory(speed=0.3, controller=sim, replan_delay=1.5, slow_unless_held=True)
    lines: list[str] = []
    Navigator(link, cfg, say=lines.append).walk_to(Pose.from_xyz_rpy(2.0, 0, 0))
    text = "\n".join(lines)
    holds = link.ex.feedback().holds
    assert holds["count"] >= 1, text
    assert "which keeps it, is dropped" in text and link.cancels >= 1, text
    assert holds["max_s"] < link.replan_delay, (holds, text)
