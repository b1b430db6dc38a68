"""Holds and lookahead replacement in the executor: a step the actual stance cannot reach is never sent, the queue
holds at it until a stitched plan replaces it (moved onto where the pivot foot really landed, never back onto its
plan), and a step handed ahead is replaced or withdrawn until the controller starts it."""
from __future__ import annotations

import time

import numpy as np
import pytest

from common.model.messages import Foot, Pose, Step, StepPlan
from common.pluginlib.params import ParameterSet
from services.step_control.controller_plugins import SimulatedWalkingController
from services.step_control.executor_params import ExecutorParams
from services.step_control.state_machine import StepExecutor
from tests.step_control.sc_helpers import straight_plan


class ScriptedLandings(SimulatedWalkingController):
    """Lands step ``i`` off by ``offsets[i]``: (dx, dy) in the world, or a number: that far toward the other foot;
    every other step on its plan."""

    def __init__(self, offsets: dict[int, tuple[float, float] | float], speed: float = 0.05, transfer: float = 0.25):
        super().__init__("scripted", {"transfer_share": transfer})
        self.initialize(ParameterSet("t", {"simulation": {"speed_factor": speed}}))
        self.offsets = offsets
        self.asked: list[tuple[int, float]] = []  # (index, y) of every step started
        self.swung: list[Step] = []

    def land(self, step: Step) -> Foot:
        self.asked.append((step.index, step.foot.pose.y))
        self.swung.append(step.copy())
        off = self.offsets.get(step.index, (0.0, 0.0))
        dx, dy = off if isinstance(off, tuple) else (0.0, -off if step.foot.leg == "left" else off)
        return Foot(step.foot.leg, Pose(step.foot.pose.position + np.array([dx, dy, 0.0]),
                                        step.foot.pose.orientation.copy()))


@pytest.fixture
def executor(executors):
    def make(ctrl: SimulatedWalkingController, **params) -> StepExecutor:
        return executors(ctrl, ExecutorParams(timeout_margin=0.3, **params))
    return make


def _replan(ex: StepExecutor, pivot: Step, first_y: float, n: int = 3) -> StepPlan:
    """A plan that starts at ``pivot`` and walks on straight, its first new step at lateral ``first_y``."""
    steps = [pivot]
    leg = "right" if pivot.foot.leg == "left" else "left"
    x = pivot.foot.pose.x
    for k in range(n):
        x += 0.25
        y = first_y if k == 0 else (0.11 if leg == "left" else -0.11)
        steps.append(Step(index=pivot.index + 1 + k, foot=Foot(leg, Pose.from_xyz_rpy(x, y)), step_duration=0.63))
        leg = "right" if leg == "left" else "left"
    return StepPlan(id="replan", steps=steps)


def test_a_step_the_actual_stance_cannot_reach_holds_until_a_replan_replaces_it(executor):
    ctrl = ScriptedLandings({0: (0.0, -0.07)})  # the left foot slips 7 cm toward the right one
    ex = executor(ctrl)
    ex.execute(straight_plan(6))
    fb = ex.wait_for(lambda f: f.hold is not None, 5)
    assert fb.last_performed == 0 and fb.hold["index"] == 1 and fb.hold["kind"] == "landing"
    assert "not reachable from where the step before it actually landed" in fb.hold["reason"]
    assert "lateral 0.150 m" in fb.hold["reason"]
    assert ex.feet().left.pose.y == pytest.approx(0.04)
    before = len(ctrl.asked)
    time.sleep(0.3)
    assert len(ctrl.asked) == before == 1  # step 1 was never sent
    # the replan starts at the performed step as it landed: its step 1 replaces the held one, not moved
    landed0 = Step(index=0, foot=ex.feet().left)
    res = ex.execute(_replan(ex, landed0, first_y=0.04 - 0.22))
    assert res["stitched"] and res["pivot"] == 0
    end = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert end.last_performed == 3 and end.holds["count"] == 1 and 0 < end.holds["max_s"] < 1.0
    assert ctrl.asked[1] == (1, pytest.approx(-0.18))


def test_a_replan_from_the_planned_pivot_is_moved_onto_the_actual_foot_not_back(executor):
    ex = executor(ScriptedLandings({0: (0.0, -0.07)}))
    ex.execute(straight_plan(6))
    ex.wait_for(lambda f: f.hold is not None, 5)
    planned0 = straight_plan(6).steps[0]
    res = ex.execute(_replan(ex, planned0, first_y=-0.11))  # planned from where step 0 should have landed
    assert res["stitched"]
    queued = {s.index: s for s in ex.queued_steps()}
    # moved by the landing error onto the actual step 0: 0.22 m to its right, as the replan meant
    assert queued[1].foot.pose.y == pytest.approx(0.04 - 0.22)
    assert ex.wait_for(lambda f: f.state == "FINISHED", 10).last_performed == 3


def test_a_hold_nothing_replaces_ends_the_walk_saying_why(executor):
    ex = executor(ScriptedLandings({0: (0.0, -0.07)}), max_hold=0.3)
    ex.execute(straight_plan(6))
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 5)
    assert end.state == "FAILED" and end.error_code == "INVALID_STEP"
    assert "held before step 1" in end.message and "not reachable" in end.message
    assert end.last_performed == 0


def test_a_landing_within_reach_needs_no_hold(executor):
    ex = executor(ScriptedLandings({0: (0.0, -0.02), 3: (0.03, 0.0)}))
    ex.execute(straight_plan(6))
    end = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert end.last_performed == 5 and end.holds["count"] == 0


def test_a_step_handed_ahead_is_replaced_until_it_starts(executor):
    ctrl = ScriptedLandings({}, speed=0.3, transfer=0.6)  # long transfers: the handed step waits ~0.11 s
    ex = executor(ctrl, lookahead=3)
    ex.execute(straight_plan(8))
    fb = ex.wait_for(lambda f: f.last_performed >= 0 and any(s["status"] == "sent" for s in f.steps), 5)
    fc = fb.first_changeable
    sent = [s["index"] for s in fb.steps if s["status"] == "sent"]
    assert sent and sent[0] == fc  # handed over but not started: still changeable
    pivot = next(s for s in ex.queued_steps() if s.index == fc - 1) if fc - 1 > fb.last_performed else \
        Step(index=fc - 1, foot=ex.feet()[straight_plan(8).steps[fc - 1].foot.leg])
    new_y = (0.11 if pivot.foot.leg == "right" else -0.11) + (0.03 if pivot.foot.leg == "right" else -0.03)
    res = ex.execute(_replan(ex, pivot, first_y=new_y, n=4))
    assert res["stitched"] and fc in res["replaced"]
    end = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert end.state == "FINISHED"
    asked = dict(ctrl.asked)
    assert asked[fc] == pytest.approx(new_y)  # the controller executed the replacement, not the old step


def test_a_step_handed_ahead_that_becomes_unreachable_is_withdrawn(executor):
    ctrl = ScriptedLandings({0: (0.0, -0.07)}, speed=0.1, transfer=0.5)
    ex = executor(ctrl, lookahead=2, max_hold=0.4)
    ex.execute(straight_plan(6))
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 5)
    assert end.state == "FAILED" and "held before step 1" in end.message
    assert [i for i, _ in ctrl.asked] == [0]  # step 1 was handed while step 0 swung, then taken back


def test_a_landing_that_leaves_the_next_step_just_out_of_reach_moves_that_step_instead_of_holding(executor):
    """Step 0 lands 4 cm toward the other foot: step 1, planned 0.22 m to the side, is 0.18 m from it, just under
    the robot's 0.185 m. Step control moves step 1 the least that makes it reachable (and step 2 from it) and walks
    on without waiting for a replan; nothing else of the plan changes."""
    ctrl = ScriptedLandings({0: (0.0, -0.04)})
    ex = executor(ctrl, max_hold=1.0)
    plan = straight_plan(6)
    ex.execute(plan)
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FINISHED" and end.last_performed == 5, end.message
    assert end.holds["count"] == 0
    sent = {s.index: s for s in ctrl.swung}
    moved = sent[1].foot.pose.position - plan.steps[1].foot.pose.position
    assert 0 < np.hypot(moved[0], moved[1]) <= 0.03 and moved[2] == 0.0
    assert ex.feet().left.pose.y - sent[1].foot.pose.y >= 0.185 - 1e-6  # reachable from where step 0 landed
    for i in (0, 2, 3, 4, 5):
        assert sent[i].foot.pose.position == pytest.approx(plan.steps[i].foot.pose.position)


def test_a_landing_too_far_off_to_move_the_next_step_still_holds_for_a_replan(executor):
    ctrl = ScriptedLandings({0: (0.0, -0.07)})  # 3.5 cm out of reach: more than max_adjustment 0.03
    ex = executor(ctrl, max_hold=0.5)
    ex.execute(straight_plan(6))
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FAILED" and "held before step 1" in end.message
    assert [i for i, _ in ctrl.asked] == [0]


def test_max_adjustment_0_holds_as_before(executor):
    ex = executor(ScriptedLandings({0: (0.0, -0.04)}), max_hold=0.4, max_adjustment=0.0)
    ex.execute(straight_plan(6))
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FAILED" and "not reachable" in end.message


class TurnedLandings(ScriptedLandings):
    """Lands step ``i`` turned by ``turns[i]`` rad about its centre, every other step on its plan."""

    def __init__(self, turns: dict[int, float]):
        super().__init__({})
        self.turns = turns

    def land(self, step: Step) -> Foot:
        foot = super().land(step)
        yaw = foot.pose.yaw + self.turns.get(step.index, 0.0)
        return Foot(foot.leg, Pose.from_xyz_rpy(foot.pose.x, foot.pose.y, foot.pose.z, yaw=yaw))


def test_a_foot_that_lands_turned_turns_the_next_step_within_reach(executor):
    """Step 1 turns out 0.28 rad; step 0 lands turned 0.15 rad the other way, which puts step 1 at 0.43 rad from it,
    over the robot's 0.40. Step control turns step 1 by the few hundredths of a radian it needs."""
    ctrl = TurnedLandings({0: 0.15})
    ex = executor(ctrl, max_hold=1.0)
    plan = straight_plan(4)
    plan.steps[1].foot = Foot("right", Pose.from_xyz_rpy(plan.steps[1].foot.pose.x, -0.11, yaw=-0.28))
    ex.execute(plan)
    end = ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 10)
    assert end.state == "FINISHED" and end.holds["count"] == 0, end.message
    sent = {s.index: s for s in ctrl.swung}
    assert -0.28 < sent[1].foot.pose.yaw <= -0.28 + 0.1
    assert sent[1].foot.pose.position[:2] == pytest.approx(plan.steps[1].foot.pose.position[:2], abs=0.03)
