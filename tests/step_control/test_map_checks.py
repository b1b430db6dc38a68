"""Queued steps follow the map: the executor with the planner's own checks (in process) holds before a step that a
new map version rejects, never sends it, and walks on once a stitched plan goes around; a check it cannot get
holds too, saying why."""
from __future__ import annotations

import math
import threading
import time

import pytest

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Step, StepPlan
from common.pluginlib.config import parameter_sets
from common.sim.worlds import World, box, ground, rasterize
from services.planner import plan_checks
from services.planner.planner import Planner
from services.step_control.controller_plugins import SimulatedWalkingController
from services.step_control.executor_params import ExecutorParams
from services.step_control.state_machine import StepExecutor
from tests.step_control.sc_helpers import simulated, straight_plan


class PlannerChecks:
    """The planner's own update_plan checks on a map the test changes (``put_box``), as step control asks for."""

    def __init__(self):
        self.params = parameter_sets()["default"]
        self.planner = Planner()
        self.planner.load(self.params)
        self.parts = [ground()]
        self.version = 1
        self.map = self._raster()
        self.calls: list[tuple[int, list[int]]] = []
        self.lock = threading.Lock()

    def _raster(self):
        m = rasterize(World(list(self.parts)), 0.02, (-1.0, 5.0), (-1.5, 1.5))
        m.version = self.version
        return m

    def put_box(self, x: float, y: float, size: float = 0.3, height: float = 0.35) -> int:
        with self.lock:
            self.parts.append(box((x, y, height / 2), (size, size, height)))
            self.version += 1
            self.map = self._raster()
            return self.version

    def __call__(self, plan: StepPlan, version: int) -> tuple[int, dict[int, str]]:
        with self.lock:
            terrain = self.map
        assert terrain.version >= version
        res = plan_checks.update_plan(plan, terrain, self.params, ["validity"], planner=self.planner)
        self.calls.append((terrain.version, [s.index for s in plan.steps]))
        return terrain.version, {int(k): v for k, v in res["messages"].items() if int(k) >= 0}


@pytest.fixture
def executor(executors):
    def make(check, **params) -> tuple[StepExecutor, SimulatedWalkingController]:
        sim = simulated(speed_factor=0.1)
        return executors(sim, ExecutorParams(timeout_margin=0.3, **params), plan_check=check), sim
    return make


def test_a_box_on_a_queued_step_holds_before_it_until_a_replan_goes_around(executor):
    checks = PlannerChecks()
    ex, sim = executor(checks)
    ex.note_terrain("m", checks.version)
    plan = straight_plan(10)
    plan.terrain_version = checks.version  # planned on this map: no check needed until it changes
    ex.execute(plan)
    ex.wait_for(lambda f: f.last_performed >= 1, 5)
    target = plan.steps[6].foot.pose
    t_box = time.monotonic()
    ex.note_terrain("m", checks.put_box(target.x + 0.1, target.y, size=0.2))
    fb = ex.wait_for(lambda f: any(b["index"] == 6 for b in f.invalid_steps), 2)
    found_s = time.monotonic() - t_box
    assert found_s < 0.5 and fb.terrain_version == checks.version
    assert "ground contact" in next(b["reason"] for b in fb.invalid_steps if b["index"] == 6)
    held = ex.wait_for(lambda f: f.hold is not None and f.hold["kind"] == "map", 5)
    assert held.hold["index"] == 6 and held.hold["kind"] == "map" and held.last_performed == 5
    time.sleep(0.2)
    assert 6 not in sim.executed and max(sim.executed) == 5
    # a replan from the last performed step that squares up short of the box replaces the held step
    pivot = Step(index=5, foot=ex.feet()[plan.steps[5].foot.leg])
    short = plan.steps[6].copy()
    short.foot.pose.position[0] = pivot.foot.pose.x
    res = ex.execute(StepPlan(id="short", steps=[pivot, short]))
    assert res["stitched"] and res["pivot"] == 5 and res["removed"] == [7, 8, 9]
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FINISHED" and end.last_performed == 6, end.message
    assert sim.landed[-1].pose.x == pytest.approx(pivot.foot.pose.x)
    assert end.holds["count"] >= 1 and end.holds["max_s"] > 0.2


def test_steps_planned_on_the_newest_map_need_no_check_and_a_new_version_checks_them_once(executor):
    checks = PlannerChecks()
    ex, _ = executor(checks)
    ex.note_terrain("m", checks.version)
    plan = straight_plan(8)
    plan.terrain_version = checks.version
    ex.execute(plan)
    ex.wait_for(lambda f: f.last_performed >= 1, 5)
    assert checks.calls == []
    ex.note_terrain("m", checks.put_box(4.5, 1.2))  # far off the path
    ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert len(checks.calls) >= 1 and all(v == checks.version for v, _ in checks.calls)
    assert ex.feedback().holds["max_s"] < 0.5


def test_a_check_that_cannot_be_had_holds_and_says_why(executor):
    def no_planner(plan, version):
        raise ServiceError(ErrorCode.TIMEOUT, "no reply from footstep/planner/status within 1 s")
    ex, sim = executor(no_planner, max_hold=0.5)
    ex.note_terrain("m", 3)
    ex.execute(straight_plan(4))  # made by hand: no terrain version, so every step needs a check
    held = ex.wait_for(lambda f: f.hold is not None and "no reply" in f.hold["reason"], 3)
    assert held.hold["kind"] == "map_check" and held.hold["index"] == 0
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 5)
    assert end.state == "FAILED" and "waits for its check against map version 3" in end.message
    assert sim.executed == []


def test_map_checks_off_walk_as_before(executor):
    ex, sim = executor(lambda plan, version: (_ for _ in ()).throw(AssertionError("no check wanted")),
                       map_check=False)
    ex.note_terrain("m", 3)
    ex.execute(straight_plan(4))
    assert ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 5).state == "FINISHED"


class SlowChecks(PlannerChecks):
    """The planner's checks at ``per_step`` seconds a step, as a planner busy with a replan answers them."""

    def __init__(self, per_step: float):
        super().__init__()
        self.per_step = per_step

    def bump(self) -> int:
        """A new map version with nothing changed (the next scan of the same ground)."""
        with self.lock:
            self.version += 1
            self.map = self._raster()
            return self.version

    def __call__(self, plan: StepPlan, version: int) -> tuple[int, dict[int, str]]:
        with self.lock:
            terrain = self.map  # the map as the check starts: newer ones arrive while it runs
        time.sleep(self.per_step * len(plan.steps))
        res = plan_checks.update_plan(plan, terrain, self.params, ["validity"], planner=self.planner)
        self.calls.append((terrain.version, [s.index for s in plan.steps]))
        return terrain.version, {int(k): v for k, v in res["messages"].items() if int(k) >= 0}


def walk_while_the_map_changes(ex, checks, plan, period: float, lead_s: float = 0.0, plan_behind: int | None = None):
    """Walk ``plan`` while a new map version comes every ``period`` s, from ``lead_s`` before the walk (the plan
    then made ``plan_behind`` versions before the newest); the walk's last feedback."""
    stop = threading.Event()

    def scans() -> None:
        while not stop.wait(period):
            ex.note_terrain("m", checks.bump())
    t = threading.Thread(target=scans, daemon=True)
    if lead_s:
        t.start()
        time.sleep(lead_s)
    if plan_behind is not None:
        plan.terrain_version = checks.version - plan_behind
    ex.execute(plan)
    if not lead_s:
        t.start()
    try:
        return ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 30)
    finally:
        stop.set()
        t.join(2)


def test_the_steps_about_to_be_sent_are_checked_first_so_a_map_changing_faster_than_a_whole_check_holds_little(
        executor):
    """Map versions every 0.15 s and checks at 40 ms a step: a check of the whole queue (0.4 s) always ends on a
    version already replaced, and the next step would wait for one that keeps up. The steps about to be sent are
    checked first, on their own, and the walk barely holds."""
    checks = SlowChecks(0.04)
    ex, sim = executor(checks, max_hold=3.0)
    ex.note_terrain("m", checks.version)
    plan = straight_plan(12)
    plan.terrain_version = checks.version
    end = walk_while_the_map_changes(ex, checks, plan, 0.15)
    assert end.state == "FINISHED", end.message
    assert end.holds["max_s"] < 0.5, end.holds
    assert sorted(sim.executed) == list(range(12))
    assert any(len(steps) <= 3 for _, steps in checks.calls)


class LaggingChecks(SlowChecks):
    """The planner's checks on its own map, which takes each version ``lag`` seconds after step control hears of
    it (the update's transfer and fusion into the planner's replica)."""

    def __init__(self, lag: float):
        super().__init__(0.0)
        self.lag = lag
        self.maps: list[tuple[float, object]] = [(0.0, self.map)]

    def bump(self) -> int:
        version = super().bump()
        with self.lock:
            self.maps.append((time.monotonic(), self.map))
        return version

    def __call__(self, plan: StepPlan, version: int) -> tuple[int, dict[int, str]]:
        with self.lock:
            terrain = [m for t, m in self.maps if t <= time.monotonic() - self.lag][-1]
        res = plan_checks.update_plan(plan, terrain, self.params, ["validity"], planner=self.planner)
        self.calls.append((terrain.version, [s.index for s in plan.steps]))
        return terrain.version, {int(k): v for k, v in res["messages"].items() if int(k) >= 0}


def test_a_planner_whose_map_lags_each_version_by_a_quarter_second_holds_little_while_versions_come_faster(
        executors):
    """Versions every 0.1 s and a planner that takes each 0.25 s after step control hears of it: a verdict is
    always two versions behind the newest. Wanting one on the newest version stood the robot for as long as the
    map kept changing (here until max_hold failed the walk); a verdict on a version replaced less than
    map_check_lag (0.5 s) ago sends each step at once. The robot walks in real time (the lag is walking time)."""
    checks = LaggingChecks(0.25)
    sim = simulated(speed_factor=1.0)
    ex = executors(sim, ExecutorParams(timeout_margin=0.3, max_hold=3.0), plan_check=checks)
    ex.note_terrain("m", checks.version)
    plan = straight_plan(6, duration=0.3)
    # the map already changes when the walk starts: the plan's own version is three behind
    end = walk_while_the_map_changes(ex, checks, plan, 0.1, lead_s=0.4, plan_behind=3)
    assert end.state == "FINISHED", end.message
    assert end.holds["max_s"] < 0.5, end.holds
    assert sorted(sim.executed) == list(range(6))
    assert all(v < checks.version for v, _ in checks.calls[-3:])  # verdicts really were on older versions


def test_a_verdict_on_a_version_replaced_longer_than_map_check_lag_ago_is_not_taken(executor):
    """A planner stuck on an old map (no version for 1 s): its verdicts are not taken, the step waits for its
    check on a recent one, saying which version it has one on."""
    checks = LaggingChecks(5.0)
    ex, sim = executor(checks, max_hold=0.8, map_check_lag=0.3)
    ex.note_terrain("m", checks.version)
    plan = straight_plan(12)
    plan.terrain_version = checks.version
    ex.note_terrain("m", checks.bump())
    ex.execute(plan)
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FAILED" and "its verdict is on version 1" in end.message, end.message
    # only the steps that start within the lag go: each takes 0.063 s (0.63 s at speed factor 0.1)
    assert len(sim.executed) <= 1 + math.ceil(0.3 / (0.63 * 0.1)), sim.executed
