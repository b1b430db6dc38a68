"""One truth for reachability: step control checks plans with the planner's own rule, for every shipped set.

A plan the planner made for a set is accepted by step control's check (after the message round trip), steps
the planner's reachability plugin accepts at the very edges of its polygon and limits are accepted too, and
steps it refuses are refused; the check follows the set the plan names, not a fixed box.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from common.model import codec
from common.model.errors import ServiceError
from common.model.messages import Feet, Foot, Pose, StepPlan, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.pluginlib.params import ParameterSet
from common.sim.worlds import make_world, rasterize
from common.walking.reachability import ReachabilityModel, in_step_polygon
from common.walking.reachability_sets import ReachabilitySets
from common.walking.stitching import StitchError, check_steps_reachable
from services.planner.core.state import FootPose, StepBatch
from services.planner.placement.store import to_foot
from services.planner.planner import Planner
from services.planner.plugins.reachability import ReachabilityPolygon
from services.step_control.controller_plugins import SimulatedWalkingController
from services.step_control.executor_params import ExecutorParams, shipped_reachability
from services.step_control.state_machine import StepExecutor
from tests.step_control.sc_helpers import straight_plan

SETS = ("default", "rtr", "thormang3", "small_humanoid", "atlas_2d")


@pytest.fixture(scope="module")
def sets():
    return parameter_sets()


def _round_trip(plan: StepPlan) -> StepPlan:
    """The plan as step control receives it (msgpack)."""
    obj, _ = codec.decode(codec.encode(plan.to_dict(), codec.MSGPACK), codec.MSGPACK)
    return StepPlan.from_dict(obj)


@pytest.mark.parametrize("name", SETS)
def test_plans_of_every_shipped_set_pass_step_controls_check(sets, name):
    """Turning, sidestepping and climbing plans (long strides at the polygon's edges) pass the executor's check."""
    ps = sets[name]
    planner = Planner()
    planner.load(ps)
    sep = ps.get_float("foot/separation")
    cell = ps.get_float("collision_check/cell_size")
    flat = rasterize(make_world("flat"), cell, (-1.0, 2.5), (-1.5, 1.5))
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
    goals = [(1.0, 0.6, 1.2, flat), (0.0, -0.5, -0.6, flat)]
    if ps.get_float("max_pitch") > 0.27 and name != "atlas_2d":  # the 15 deg ramp is within its tilt limit
        goals.append((2.0, 0.0, 0.0, rasterize(make_world("pitch_ramp"), cell, (-1.0, 3.0), (-1.0, 1.0))))
    for gx, gy, gyaw, terrain in goals:
        req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw), start=start, max_planning_time=1.0,
                              mode="2d" if name == "atlas_2d" else "3d")
        res = planner.plan(req, terrain)
        assert res.ok, (name, gx, gy, res.message)
        plan = _round_trip(res.plan)
        assert plan.parameter_set == name
        reach = shipped_reachability()(plan)
        check_steps_reachable(plan.steps, reach, plan.start)  # raises StitchError if refused
        assert reach.set_name == name  # the executor's default resolver: the plan's own set


def _edge_samples(model: ReachabilityModel, rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """(n, 2) relative steps within 6 mm of the grown polygon's boundary (where a second rule would disagree)."""
    poly = model.polygon
    k = rng.integers(0, len(poly), n)
    t = rng.random(n)
    a, b = poly[k], poly[(k + 1) % len(poly)]
    p = a + t[:, None] * (b - a)
    d = b - a
    normal = np.column_stack([d[:, 1], -d[:, 0]]) / np.linalg.norm(d, axis=1)[:, None]
    centre = poly.mean(axis=0)
    normal *= np.sign(((p - centre) * normal).sum(1))[:, None]  # outward
    return p + normal * (model.tolerance + rng.uniform(-0.006, 0.006, n))[:, None]


@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("leg", ["left", "right"])
def test_steps_at_the_edges_get_the_planners_verdict(sets, name, leg):
    """Steps on both sides of the grown polygon's edge and at the yaw, height and tilt limits: what the plugin
    accepts step control accepts (after quaternions and msgpack); what is clearly beyond, it refuses."""
    ps = sets[name]
    plug = ReachabilityPolygon(name="reachability_polygon")
    plug.configure(ps)
    model = ReachabilityModel.from_params(ps)
    assert model.tolerance == plug.tolerance and np.array_equal(model.polygon, plug.poly)
    rng = np.random.default_rng(7)
    xy = _edge_samples(model, rng)
    n = len(xy)
    sign = 1.0 if leg == "left" else -1.0
    yaw_rel = rng.choice([model.yaw_lo, model.yaw_hi, 0.5 * (model.yaw_lo + model.yaw_hi)], n)
    dz = rng.choice([-model.max_dz, 0.0, model.max_dz], n)
    roll = rng.choice([-model.max_roll, 0.0, model.max_roll], n)
    pitch = rng.choice([-model.max_pitch, 0.0, model.max_pitch], n)
    stance = FootPose(1 if leg == "left" else 0, 1.3, -0.4, 0.3, 0.02, -0.03, 0.7)  # turned, tilted, raised
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    x = stance.x + c * xy[:, 0] - s * sign * xy[:, 1]
    y = stance.y + s * xy[:, 0] + c * sign * xy[:, 1]
    batch = StepBatch.build(0 if leg == "left" else 1, stance, stance, x, y, stance.yaw + sign * yaw_rel,
                            stance.z + dz, roll, pitch)
    planner_ok = plug.reachable(None, batch)
    assert planner_ok.any() and (~planner_ok).any()
    st_msg = to_foot(stance)
    swings = [to_foot(batch.foot(i)) for i in range(n)]
    obj, _ = codec.decode(codec.encode({"s": [f.to_dict() for f in swings]}, codec.MSGPACK), codec.MSGPACK)
    swings = [Foot.from_dict(d) for d in obj["s"]]
    control_ok = model.check_pairs([st_msg] * n, swings)
    assert np.all(control_ok[planner_ok]), "step control refused steps the planner accepts"
    clearly_out = ~in_step_polygon(xy[:, 0], xy[:, 1], model.polygon, model.tolerance + 0.004)
    assert clearly_out.any()
    assert not np.any(control_ok[clearly_out]), "step control accepted steps clearly outside the polygon"
    assert np.array_equal(control_ok, planner_ok) or (control_ok != planner_ok).mean() < 0.002


def test_the_plans_set_decides_not_a_fixed_box(sets):
    """A 0.30 m stride is fine for atlas and beyond thormang3's polygon (0.13 m forward): the same steps are
    accepted when the plan says ``default`` and refused, naming the set, when it says ``thormang3``."""
    plan = straight_plan(4)
    for s in plan.steps:
        s.foot.pose.position[0] *= 1.2
    plan.parameter_set = "default"
    ex = StepExecutor(ExecutorParams(start_tolerance=-1))
    try:
        ctl = SimulatedWalkingController("sim")
        ctl.initialize(ParameterSet("t", {"simulation": {"speed_factor": 0.01}}))
        ex.set_controller(ctl)
        other = StepPlan.from_dict(plan.to_dict())
        other.parameter_set = "thormang3"
        with pytest.raises(StitchError, match="step polygon of parameter set 'thormang3'"):
            ex.execute(other)
        assert ex.state.value == "READY"
        assert ex.execute(plan)["accepted"]
    finally:
        ex.close()


def test_unknown_set_is_refused_with_a_reason():
    plan = straight_plan(2)
    plan.parameter_set = "no_such_robot"
    with pytest.raises(ServiceError, match="no_such_robot"):
        ReachabilitySets(fetch=None, shipped=parameter_sets).model_for(plan)


def test_planner_role_set_checks_plans_naming_none(sets):
    book = ReachabilitySets(fetch=None, shipped=parameter_sets)
    book.follow(sets["thormang3"])
    assert book.model_for(straight_plan(2)).set_name == "thormang3"
    fetched = []

    def fetch(name):
        fetched.append(name)
        ps = sets["default"].merged({"step_range": {"yaw": [-0.1, 0.1]}})
        ps.revision = 9
        return ps
    book = ReachabilitySets(fetch=fetch, shipped=None)
    plan = straight_plan(2)
    plan.parameter_set, plan.parameter_revision = "default", 9
    assert book.model_for(plan).yaw_hi == pytest.approx(0.1) and fetched == ["default"]
    book.model_for(plan)
    assert fetched == ["default"], "a set already known at that revision is not fetched again"
