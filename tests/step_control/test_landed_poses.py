"""Landed poses through the executor: the robot's feet are where each foot actually landed, the feedback and the
journal keep planned against actual, and a controller that reports no pose keeps the planned feet and says so."""
from __future__ import annotations

import json
import threading

import pytest

from common.model.messages import Step
from services.step_control.controller_plugins import SimulatedWalkingController, StepControllerPlugin
from services.step_control.executor_params import ExecutorParams
from services.step_control.journal import Journal
from services.step_control.landings import NOT_YET, PLANNED_ONLY, REPORTED
from services.step_control.state_machine import StepExecutor
from tests.step_control.sc_helpers import simulated, straight_plan


class NoPoseController(StepControllerPlugin):
    """Reports every step done a moment later, without saying where the foot landed."""

    def execute_step(self, step: Step) -> None:
        threading.Timer(0.01, self.report, (step,)).start()


def _sim(**landing) -> SimulatedWalkingController:
    return simulated(speed_factor=0.02, seed=5, landing=landing)


@pytest.fixture
def executor(tmp_path, executors):
    made = []

    def make(plugin: StepControllerPlugin) -> tuple[StepExecutor, Journal]:
        journal = Journal(tmp_path / f"walk{len(made)}.journal")
        made.append(journal)
        return executors(plugin, ExecutorParams(timeout_margin=0.3), journal=journal), journal
    return make


def test_feet_feedback_and_journal_keep_the_actual_landing(executor):
    ex, journal = executor(_sim(bias=[0.0, 0.02, 0.0, 0.0]))
    assert ex.feedback().landed_poses == NOT_YET
    plan = straight_plan(6)
    ex.execute(plan)
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert fb.last_performed == 5 and fb.landed_poses == REPORTED
    feet = ex.feet()
    # every foot landed 2 cm to its own left: the feet the robot stands on, not the planned ones
    assert feet.left.pose.y == pytest.approx(0.11 + 0.02) and feet.right.pose.y == pytest.approx(-0.11 + 0.02)
    assert feet.right.pose.x == pytest.approx(1.5)
    assert [r["index"] for r in fb.landings] == [0, 1, 2, 3, 4, 5]
    for rec in fb.landings:
        planned = plan.steps[rec["index"]].foot.pose
        assert rec["planned"]["position"] == pytest.approx(list(planned.position))
        assert rec["actual"]["position"][1] == pytest.approx(planned.y + 0.02)
        assert rec["error"]["position_m"] == pytest.approx(0.02) and rec["error"]["yaw_rad"] == pytest.approx(0.0)
        assert rec["reported"] and not rec["off"]  # 2 cm is within the default landing tolerance
    performed = [json.loads(line) for line in journal.path.read_text().splitlines()
                 if json.loads(line)["event"] == "performed"]
    assert len(performed) == 6
    last = performed[-1]
    assert last["landing"]["actual"]["position"][1] == pytest.approx(-0.09)
    assert last["landing"]["error"]["position_m"] == pytest.approx(0.02)
    assert last["feet"]["right"]["pose"]["position"][1] == pytest.approx(-0.09)


def test_a_landing_beyond_the_tolerance_is_marked_off(executor):
    ex, _ = executor(_sim(bias=[0.0, 0.0, 0.0, 0.2]))
    ex.execute(straight_plan(2))
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert all(r["off"] and r["error"]["yaw_rad"] == pytest.approx(0.2) for r in fb.landings)


def test_a_controller_that_reports_no_pose_keeps_the_planned_feet_and_says_so(executor):
    ex, _ = executor(NoPoseController("no_pose"))
    ex.execute(straight_plan(4))
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert fb.last_performed == 3 and fb.landed_poses == PLANNED_ONLY
    assert ex.feet().right.pose.y == pytest.approx(-0.11) and ex.feet().right.pose.x == pytest.approx(1.0)
    assert all(not r["reported"] and r["error"]["position_m"] == 0.0 for r in fb.landings)


def test_the_simulated_controller_walks_a_started_step_once_whatever_comes_for_it_later():
    """The bridge protocol: a newer message for a step whose swing began replaces nothing. A step handed again just
    after its start (step control withdrew it before the start reached it, then sent its replan's version) is not
    walked a second time, so the next step's report does not wait a whole step behind the copy."""
    sim = simulated(speed_factor=0.05)
    plan = straight_plan(2)
    reports: list[int] = []
    started = threading.Event()

    def on_start(index: int) -> None:
        if index == 0:
            moved = plan.steps[0].copy()
            moved.foot.pose.position[1] += 0.05
            sim.execute_step(moved)  # too late: step 0 is in its swing
            started.set()
    done = threading.Event()

    def on_report(index, ok, message, foot) -> None:
        reports.append(index)
        if index == 1:
            done.set()
    sim.attach(on_report, on_start=on_start)
    sim.start_walk(plan.start)
    sim.execute_step(plan.steps[0])
    assert started.wait(5.0)
    sim.execute_step(plan.steps[1])
    assert done.wait(5.0)
    time_left = threading.Event()
    time_left.wait(0.2)
    sim.close()
    assert reports == [0, 1], reports
    assert sim.executed == [0, 1], sim.executed
