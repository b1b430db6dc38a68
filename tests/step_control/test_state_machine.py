"""Every transition of the step controller's state machine, with the simulated walking controller."""
from __future__ import annotations

import time

import pytest

from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.params import ParameterSet
from services.step_control.controller_plugins import SimulatedWalkingController
from services.step_control.executor_params import ExecutorParams
from services.step_control.journal import Journal
from services.step_control.state_machine import StepExecutor
from services.step_control.walk_feedback import State
from tests.step_control.sc_helpers import straight_plan

FAST = 0.02  # speed factor: a 0.63 s step takes 12.6 ms


def _sim(speed: float = FAST) -> SimulatedWalkingController:
    sim = SimulatedWalkingController("sim")
    sim.initialize(ParameterSet("t", {"simulation": {"speed_factor": speed}}))
    return sim


@pytest.fixture
def run():
    made = []

    def make(speed: float = FAST, journal: Journal | None = None, params: ExecutorParams | None = None,
             controller: bool = True):
        events: list[tuple[str, dict]] = []
        ex = StepExecutor(params or ExecutorParams(timeout_margin=0.2), journal=journal,
                          listener=lambda k, d: events.append((k, d)))
        sim = _sim(speed)
        if controller:
            ex.set_controller(sim)
        made.append(ex)
        return ex, sim, events
    yield make
    for ex in made:
        ex.close()


def _feedbacks(events):
    return [d["feedback"] for k, d in events if k == "feedback"]


def _assert_monotonic(events):
    by_walk: dict[int, list] = {}
    for fb in _feedbacks(events):
        by_walk.setdefault(fb.walk_id, []).append(fb)
    for fbs in by_walk.values():
        for a, b in zip(fbs, fbs[1:]):
            assert b.last_performed >= a.last_performed
            assert b.currently_executing >= a.currently_executing
            assert b.first_changeable >= a.first_changeable


def test_not_ready_until_a_controller_is_set(run):
    ex, sim, _ = run(controller=False)
    assert ex.state == State.NOT_READY
    with pytest.raises(ServiceError) as e:
        ex.execute(straight_plan(3))
    assert e.value.code == ErrorCode.NO_PLUGIN_AVAILABLE
    ex.set_controller(sim)
    assert ex.state == State.READY


def test_ready_active_finished_and_feet_move(run):
    ex, sim, events = run()
    plan = straight_plan(6)
    reply = ex.execute(plan)
    assert reply["walk_id"] == 1 and ex.state == State.ACTIVE
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 5)
    assert fb.last_performed == 5 and fb.queue_size == 0 and not fb.stopped
    assert sim.executed == list(range(6))
    feet = ex.feet()
    assert feet.left.pose.x == pytest.approx(1.25) and feet.right.pose.x == pytest.approx(1.5)
    _assert_monotonic(events)
    # FINISHED -> ACTIVE with a new plan
    ex.execute(straight_plan(2, x0=1.5, plan_id="second", start=ex.feet()))
    assert ex.wait_for(lambda f: f.state == "FINISHED" and f.walk_id == 2, 5).plan_id == "second"


def test_pause_finishes_current_step_then_holds_and_resume_continues(run):
    ex, sim, events = run(speed=0.1)
    ex.execute(straight_plan(8))
    ex.wait_for(lambda f: f.last_performed >= 1, 5)
    ex.pause()
    fb = ex.wait_for(lambda f: f.state == "PAUSED", 5)
    held = fb.last_performed
    assert fb.currently_executing == held and fb.first_changeable == held + 1
    time.sleep(0.3)
    assert ex.feedback().last_performed == held and sim.executed[-1] == held
    # updates are accepted while PAUSED
    res = ex.execute(straight_plan(10, plan_id="longer"))
    assert res["stitched"] and res["pivot"] == held + 1
    ex.resume()
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 5)
    assert fb.last_performed == 9 and sim.executed == list(range(10))
    _assert_monotonic(events)


def test_resume_before_pause_takes_effect_cancels_it(run):
    ex, _, _ = run(speed=0.2)
    ex.execute(straight_plan(4))
    ex.pause()
    assert ex.feedback().pause_requested
    ex.resume()
    assert not ex.feedback().pause_requested
    assert ex.wait_for(lambda f: f.state in ("FINISHED", "PAUSED"), 5).state == "FINISHED"


def test_soft_stop_finishes_current_step(run):
    ex, sim, _ = run(speed=0.1)
    ex.execute(straight_plan(10))
    ex.wait_for(lambda f: f.currently_executing >= 2 and f.last_performed < f.currently_executing, 5)
    executing = ex.stop()["feedback"]["currently_executing"]
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 5)
    assert fb.stopped and fb.last_performed == executing and sim.executed[-1] == executing


def _paused(run, steps: int):
    """A slow executor paused in a walk of ``steps`` straight steps."""
    ex, _, _ = run(speed=0.1)
    ex.execute(straight_plan(steps))
    ex.pause()
    ex.wait_for(lambda f: f.state == "PAUSED", 5)
    return ex


def test_stop_while_paused_finishes(run):
    ex = _paused(run, 10)
    ex.stop()
    assert ex.state == State.FINISHED and ex.feedback().stopped


def test_emergency_stop_halts_now(run):
    ex, sim, _ = run(speed=0.5)
    ex.execute(straight_plan(10))
    ex.wait_for(lambda f: f.currently_executing == 0, 5)
    ex.emergency_stop()
    fb = ex.feedback()
    assert fb.state == "FAILED" and fb.error_code == "CANCELLED" and fb.last_performed == -1
    time.sleep(0.5)
    assert sim.executed == []  # the step in flight was dropped, not finished
    ex.execute(straight_plan(2))  # FAILED -> ACTIVE
    assert ex.state == State.ACTIVE


def test_step_failure_fails_the_walk(run):
    ex, sim, _ = run(params=ExecutorParams(timeout_margin=2.0))  # a loaded CI machine timed out step 1 at 0.2 s
    sim.inject_fault("fail", 3)
    ex.execute(straight_plan(6))
    fb = ex.wait_for(lambda f: f.state == "FAILED", 5)
    assert fb.last_performed == 2 and "step 3 failed" in fb.message and "simulated fault" in fb.message


def test_step_never_reported_done_times_out(run):
    ex, sim, _ = run(params=ExecutorParams(timeout_factor=2.0, timeout_margin=0.1))
    sim.inject_fault("hang", 2)
    ex.execute(straight_plan(6))
    fb = ex.wait_for(lambda f: f.state == "FAILED", 5)
    assert fb.error_code == "TIMEOUT" and fb.last_performed == 1 and "step 2 was not reported done" in fb.message


def test_continuous_walking_update_while_active(run):
    ex, sim, events = run(speed=0.05)
    ex.execute(straight_plan(8))
    ex.wait_for(lambda f: f.last_performed >= 2, 5)
    fc = ex.feedback().first_changeable
    leg = "left" if fc % 2 == 0 else "right"
    new = straight_plan(12, first_index=fc, x0=7.0, y0=-2.0, first_leg=leg, plan_id="extended")
    res = ex.execute(new)
    assert res["stitched"] and res["pivot"] >= fc
    fb = ex.wait_for(lambda f: f.state == "FINISHED", 10)
    assert fb.last_performed == fc + 11 and sim.executed == list(range(fc + 12))
    assert ex.feet()[("left" if (fc + 11) % 2 == 0 else "right")].pose.x == pytest.approx(0.25 * (fc + 12))
    states = [d["state"] for k, d in events if k == "state"]
    assert states == ["READY", "ACTIVE", "FINISHED"]  # never stopped or paused in between
    _assert_monotonic(events)


def test_refused_update_leaves_walk_untouched(run):
    ex = _paused(run, 8)
    before = [s.to_dict() for s in ex.queued_steps()]
    fc = ex.feedback().first_changeable
    bad_leg = "right" if fc % 2 == 0 else "left"
    with pytest.raises(ServiceError, match=f"wrong foot at the pivot step {fc}"):
        ex.execute(straight_plan(4, first_index=fc, first_leg=bad_leg))
    gap = straight_plan(5, first_index=fc, first_leg="left" if fc % 2 == 0 else "right")
    del gap.steps[2]
    with pytest.raises(ServiceError, match="gap in its step indices"):
        ex.execute(gap)
    with pytest.raises(ServiceError) as e:
        ex.execute(straight_plan(3), mode="new")
    assert e.value.code == ErrorCode.BUSY
    assert [s.to_dict() for s in ex.queued_steps()] == before and ex.state == State.PAUSED


def test_controller_swap_refused_while_walking(run):
    ex, _, _ = run(speed=0.2)
    ex.execute(straight_plan(4))
    with pytest.raises(ServiceError) as e:
        ex.set_controller(_sim())
    assert e.value.code == ErrorCode.BUSY


def test_journal_recovery_resumes_without_repeating(tmp_path, run):
    path = tmp_path / "journal.jsonl"
    ex, sim, _ = run(speed=0.1, journal=Journal(path))
    ex.execute(straight_plan(10))
    ex.wait_for(lambda f: f.last_performed >= 3, 5)
    ex.close()  # the executor goes away mid-walk without ending it, as in a crash
    performed_before = list(sim.executed)
    rec = Journal(path).recover()
    assert not rec.ended and rec.last_performed == performed_before[-1] and rec.performed == performed_before
    ex2, sim2, _ = run(speed=FAST, journal=Journal(path), controller=False)
    assert ex2.state == State.NOT_READY and ex2.feedback().recovered
    ex2.set_controller(sim2)
    fb = ex2.feedback()
    assert fb.state == "PAUSED" and fb.last_performed == rec.last_performed
    ex2.resume()
    ex2.wait_for(lambda f: f.state == "FINISHED", 5)
    assert sim2.executed == list(range(rec.last_performed + 1, 10))
    assert ex2.feet().right.pose.x == pytest.approx(2.5) and ex2.feet().left.pose.x == pytest.approx(2.25)


def test_plan_from_another_stance_is_refused(run):
    ex, _, _ = run()
    ex.execute(straight_plan(2))
    ex.wait_for(lambda f: f.state == "FINISHED", 5)
    with pytest.raises(ServiceError) as e:
        ex.execute(straight_plan(4))  # starts at the origin, the robot stands 0.5 m further
    assert e.value.code == ErrorCode.INVALID_START and "left foot" in e.value.message
    assert ex.state == State.FINISHED and ex.feedback().walk_id == 1


def test_journal_stays_bounded_and_recovers_after_compaction(tmp_path):
    j = Journal(tmp_path / "j.jsonl", max_records=10)
    plan = straight_plan(30)
    j.start_walk(1, plan.to_dict(), None)
    for i in range(20):
        j.sent(1, i)
        j.performed(1, i, {"n": i})
    lines = (tmp_path / "j.jsonl").read_text().splitlines()
    assert len(lines) <= 11
    rec = Journal(tmp_path / "j.jsonl").recover()
    assert rec.last_performed == 19 and rec.feet == {"n": 19} and not rec.ended
    assert [s["index"] for s in rec.remaining()] == list(range(20, 30))


def test_emergency_stop_while_paused_fails_the_walk(run):
    ex = _paused(run, 6)
    ex.emergency_stop()
    assert ex.state == State.FAILED and ex.feedback().error_code == "CANCELLED"


def test_commands_that_make_no_sense_are_refused_without_change(run):
    ex, _, _ = run()
    with pytest.raises(ServiceError, match="cannot pause in state READY"):
        ex.pause()
    with pytest.raises(ServiceError, match="nothing to resume in state READY"):
        ex.resume()
    with pytest.raises(ServiceError, match="nothing to update"):
        ex.execute(straight_plan(3), mode="update")
    assert ex.stop()["state"] == "READY" and ex.emergency_stop()["state"] == "READY"
    assert ex.state == State.READY and ex.feedback().walk_id == 0


def test_a_controller_that_raises_fails_the_walk_not_the_executor(run):
    class Broken(SimulatedWalkingController):
        def execute_step(self, step):
            if step.index == 2:
                raise RuntimeError("motor driver offline")
            super().execute_step(step)

    ex, _, _ = run(controller=False)
    broken = Broken("broken")
    broken.initialize(ParameterSet("t", {"simulation": {"speed_factor": FAST}}))
    ex.set_controller(broken)
    ex.execute(straight_plan(5))
    fb = ex.wait_for(lambda f: f.state == "FAILED", 5)
    assert fb.last_performed == 1 and "motor driver offline" in fb.message and fb.error_code == "INTERNAL"
    ex.execute(straight_plan(1, x0=float(ex.feet().center().x), start=ex.feet()))
    assert ex.wait_for(lambda f: f.state in ("FINISHED", "FAILED"), 5).state == "FINISHED"


def test_feedback_matches_its_schema_and_lists_step_status(run):
    from common.model.schemas import validate

    ex, _, _ = run(speed=0.2)
    ex.execute(straight_plan(5))
    fb = ex.wait_for(lambda f: f.currently_executing == 1 and f.last_performed == 0, 5)
    validate("step_control_feedback", fb.to_dict())
    assert fb.steps[:2] == [{"index": 1, "status": "executing"}, {"index": 2, "status": "queued"}]
