"""A plan check prepares the planner's plugins over the checked steps' box only: its verdicts, messages, costs and
risks are those of the same check prepared over the search region round the start (the path it replaced)."""
from __future__ import annotations

import pytest

from common.model.messages import Feet, Foot, Pose, Step, StepPlan, StepPlanRequest
from common.sim.worlds import World, box, ground, rasterize
from services.planner import plan_checks


def _windows(plan: StepPlan, n: int) -> list[StepPlan]:
    """Every run of ``n`` queued steps of ``plan`` as step control asks for it: from the stance before its first."""
    feet = {"left": plan.start.left, "right": plan.start.right}
    out = []
    for k, step in enumerate(plan.steps):
        if k + n <= len(plan.steps) and k % 2 == 0:
            out.append(StepPlan(id=f"w{k}", start=Feet(feet["left"], feet["right"]),
                                steps=[Step.from_dict(s.to_dict()) for s in plan.steps[k:k + n]],
                                data={"mode": "3d"}))
        feet[step.foot.leg] = step.foot
    return out


def _moved(window: StepPlan, dx: float, dy: float, dyaw: float = 0.0) -> StepPlan:
    """``window`` with its second step moved by (dx, dy, dyaw) in the world frame."""
    out = StepPlan.from_dict(window.to_dict())
    s = out.steps[1]
    p = s.foot.pose
    s.foot = Foot(s.foot.leg, Pose.from_xyz_rpy(p.x + dx, p.y + dy, p.z, 0.0, 0.0, p.yaw + dyaw))
    return out


def _verdicts(out: dict) -> tuple:
    return (out["valid"], out["invalid_steps"], out["messages"],
            [(s.valid, s.colliding, round(s.cost, 9), round(s.risk, 9)) for s in out["plan"].steps])


def _stones_and_boxes() -> World:
    """A gap half a metre deep crossed on two stones, a box to step round and a wall beside the way."""
    top = lambda x0, x1, y0, y1: box((0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.25), (x1 - x0, y1 - y0, 0.5))
    parts = [ground(-0.5), top(-1.5, 1.2, -2.0, 2.0), top(2.0, 4.5, -2.0, 2.0), top(1.25, 1.55, 0.0, 0.25),
             top(1.6, 1.9, -0.25, 0.0), box((0.6, -0.35, 0.1), (0.3, 0.3, 0.2)), box((1.0, 0.75, 1.0), (3.0, 0.1, 2.0))]
    return World(parts, name="stones_and_boxes")


@pytest.fixture(scope="module")
def maps(scanned_maps):
    """(name, map planned on, map checked on, goal): the check's map may have changed since (a box dropped on the
    way and a pillar beside it)."""
    world, fused = scanned_maps("mixed")
    stones = _stones_and_boxes()
    late = World(stones.parts + [box((2.6, 0.0, 0.1), (0.2, 0.2, 0.2)), box((2.9, 0.45, 1.0), (0.2, 0.2, 2.0))])
    grid = lambda w: rasterize(w, 0.02, (-1.5, 4.5), (-2.0, 2.0))
    return [("mixed (fused scans)", fused, fused, world.goal), ("stones and boxes", grid(stones), grid(stones), (3.4, 0.0, 0.0)),
            ("stones, then a box and a pillar", grid(stones), grid(late), (3.4, 0.0, 0.0))]


def test_a_check_over_the_steps_box_gives_the_verdicts_of_a_check_over_the_search_region(planner, params, maps,
                                                                                          start_feet):
    ps = params["default"]
    reasons: set[str] = set()
    checked = 0
    for name, terrain, checked_on, goal in maps:
        res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], 0.0, 0.0, 0.0, goal[2]),
                                           start=start_feet), terrain)
        assert res.plan is not None and len(res.plan.steps) >= 6, (name, res.message)
        for n in (3, 6):
            for w in _windows(res.plan, n):
                cases = [w] + [_moved(w, dx, dy, dyaw) for dx, dy, dyaw in
                               ((0.0, 0.06, 0.0), (0.12, 0.0, 0.3), (0.0, -0.15, 0.0), (0.3, 0.1, 0.0), (0.06, 0.0, 0.0))]
                for case in cases:
                    for modes in (["validity"], ["3d", "validity", "cost"]):
                        fast = plan_checks.update_plan(case, checked_on, ps, modes, planner=planner)
                        slow = plan_checks.update_plan(case, checked_on, ps, modes, planner=planner, compact=False)
                        assert _verdicts(fast) == _verdicts(slow), (name, case.id, modes)
                        reasons |= {m.split(" (")[0].split(" 0.")[0] for m in fast["messages"].values()}
                        checked += 1
    assert checked > 100
    for why in ("collides", "ground contact", "not reachable from the step before"):
        assert any(r.startswith(why) for r in reasons), (why, reasons)


def test_a_step_far_from_the_checks_start_is_judged_on_the_map_under_it(planner, params, flat_map, start_feet):
    """The swing of a queued step 3.6 m from the check's start crosses a hurdle higher than any swing: the check
    rejects it. Prepared over the search region round the start of a check without a goal (step control's, 1.5 m
    round the start), that swing was read off the clearance grid's clamped edge, the bare ground, and passed."""
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(4.0, 0.0, 0.0), start=start_feet), flat_map)
    assert res.ok, res.message
    rights = [s for s in res.plan.steps if s.foot.leg == "right" and s.foot.pose.x > 2.8]
    a, b = rights[0], rights[1]
    x = 0.5 * (a.foot.pose.x + b.foot.pose.x)
    assert b.foot.pose.x - a.foot.pose.x > 0.26 + 0.08, "the hurdle fits between the two footholds"
    hurdle = box((x, -0.13, 0.225), (0.04, 0.14, 0.45))
    changed = rasterize(World([ground(), hurdle]), 0.02, (-1.5, 4.5), (-2.0, 2.0))
    queued = StepPlan.from_dict(res.plan.to_dict())
    queued.goal = None
    out = plan_checks.update_plan(queued, changed, params["default"], ["validity"], planner=planner)
    assert out["invalid_steps"] == [b.index], out["messages"]
    assert "too high a swing" in out["messages"][str(b.index)]
