"""Every shipped parameter set plans on terrain built from simulated scans, or names the limit it cannot pass."""
from __future__ import annotations

import math
import re
import subprocess
import time

import numpy as np
import pytest

from common.model.errors import ErrorCode
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import request_once
from common.sim.worlds import World, ground, rasterize, step
from services.planner.plan_checks import update_plan
from services.planner.planner import Planner
from tests.planner.conftest import SCENARIOS
from tests.procs import spawn, stop

SETS = ("default", "rtr", "thormang3", "small_humanoid", "atlas_2d")
# What each robot cannot do, by its own limits: small_humanoid's 0.05 m max step height is below the 0.15 m
# cinder blocks (and its search region is too narrow to go round the 2 m lane); its and thormang3's max_pitch
# of 0.25 rad (14.3 deg) is a hair under the 15 deg ramp, so whether a scanned ramp passes depends on its noise.
CANNOT = {("small_humanoid", "chevron_hurdle"): "max_step_height", ("small_humanoid", "mixed"): "max_step_height"}
MAYBE = {("small_humanoid", "pitch_ramp"): "max_pitch", ("thormang3", "pitch_ramp"): "max_pitch"}


def plan(params, name: str, terrain, goal: tuple[float, float, float], **kw):
    p = Planner()
    p.load(params[name])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params[name].get_float("foot/separation"))
    kw.setdefault("max_planning_time", 5.0)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], 0.0, 0.0, 0.0, goal[2]), start=start,
                          mode="2d" if name == "atlas_2d" else "3d", first_solution_only=True, **kw)
    return p.plan(req, terrain)


def sole_known(terrain, foot, length: float, width: float) -> float:
    """The fraction of a sole's area over scanned cells."""
    u, v = (a.ravel() for a in np.meshgrid(np.linspace(-0.5, 0.5, 9) * length, np.linspace(-0.5, 0.5, 5) * width))
    yaw = foot.pose.yaw
    x = foot.pose.x + np.cos(yaw) * u - np.sin(yaw) * v
    y = foot.pose.y + np.sin(yaw) * u + np.cos(yaw) * v
    return float(terrain.known_at(np.column_stack([x, y])).mean())


def assert_walkable(params, name: str, res, terrain, goal) -> None:
    """The plan reaches the goal, alternates feet, keeps to the set's step height, lands on scanned ground and
    re-validates on the map."""
    assert res.ok, (name, res.status, res.message)
    steps = res.plan.steps
    assert [s.foot.leg for s in steps[1:]] == [("right" if s.foot.leg == "left" else "left") for s in steps[:-1]]
    mid = 0.5 * (steps[-1].foot.pose.position[:2] + steps[-2].foot.pose.position[:2])
    assert math.hypot(mid[0] - goal[0], mid[1] - goal[1]) < 0.1
    if name != "atlas_2d":
        zs = [res.plan.start[steps[0].foot.leg].pose.z] + [s.foot.pose.z for s in steps]
        assert max(abs(b - a) for a, b in zip(zs, zs[1:])) <= params[name].get_float("max_step_height") + 1e-6
        known = [sole_known(terrain, s.foot, params[name].get_float("foot/size/x"),
                            params[name].get_float("foot/size/y")) for s in steps]
        assert min(known) >= 1.0 - params[name].get_float("foot_contact_support/max_unknown") - 0.05, known
    checked = update_plan(res.plan, terrain, params[name], ("validity",))
    assert checked["valid"], (name, checked["messages"])


@pytest.mark.parametrize("name", SETS)
def test_every_set_plans_each_scenario_it_can_on_scanned_maps(name, params, scanned_maps):
    for scenario in SCENARIOS:
        world, terrain = scanned_maps(scenario)
        res = plan(params, name, terrain, world.goal)
        limit = CANNOT.get((name, scenario)) or (MAYBE.get((name, scenario)) if not res.ok else None)
        if limit is None:
            assert_walkable(params, name, res, terrain, world.goal)
        else:
            assert res.status == ErrorCode.NO_SOLUTION, (name, scenario, res.message)
            assert f"exceeds {name}'s {limit}" in res.message, res.message


def test_a_riser_above_the_step_height_is_named_with_both_numbers(params):
    """thormang3 facing a 0.15 m riser across the whole map: the reason names the limit, with both numbers
    (whether the search proves there is no plan in time or runs out of time); a too short step is named too."""
    world = World([ground(), step(1.0, 6.0, 0.15, (-6.0, 6.0))], "riser", goal=(2.0, 0.0, 0.0))
    terrain = rasterize(world, 0.02, (-1.0, 3.0), (-1.5, 1.5))
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), 0.217)
    goal = Pose.from_xyz_rpy(2.0, 0.0, 0.15)
    p = Planner()
    p.load(params["thormang3"].merged({"max_step_height": 0.10}))
    res = p.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=1.5), terrain)
    assert not res.ok and res.status in (ErrorCode.NO_SOLUTION, ErrorCode.TIMEOUT)
    m = re.search(r"a riser of (\d\.\d\d) m at \((\d\.\d\d), ", res.message)
    assert m, res.message
    assert float(m.group(1)) == pytest.approx(0.15, abs=0.01) and float(m.group(2)) == pytest.approx(1.0, abs=0.05)
    assert "exceeds thormang3's max_step_height 0.10 m" in res.message, res.message
    p.load(params["thormang3"])  # its shipped 0.20 m is high enough: it climbs with its feet turned across the edge
    res = p.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=10.0, first_solution_only=True), terrain)
    assert res.ok, res.message
    assert res.plan.steps[-1].foot.pose.z == pytest.approx(0.15, abs=0.02)
    # feet that cannot turn (a yaw range inside one lattice bin) must cross straight, and 0.13 m steps are too short:
    # the search proves there is no plan
    p.load(params["thormang3"].merged({"step_range": {"yaw": [-0.05, 0.05]}}))
    res = p.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=30.0), terrain)
    assert res.status == ErrorCode.NO_SOLUTION and res.stats["search_status"] == "exhausted", res.message
    assert "max_step_height" not in res.message
    assert "riser at (1.0" in res.message and "needs a step of at least 0.19 m" in res.message, res.message
    assert "more than thormang3's longest step, 0.13 m" in res.message, res.message


@pytest.mark.timeout(180)
def test_sets_that_failed_at_the_start_plan_on_the_live_sensor_map(router, params):
    """Sim sensor -> terrain service (own processes) -> replica: rtr, thormang3 and small_humanoid plan from the
    origin on what the service fused (the ground at their first steps used to be unscanned)."""
    from common.terrain.terrain_replica import TerrainReplica
    ns = "sets_live"
    session = router.session()
    svc = spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", ns],
                stdout=subprocess.DEVNULL)
    sensor = None
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                request_once(session, f"{ns}/terrain/status", timeout=2.0)
                break
            except Exception:
                time.sleep(0.2)
        sensor = spawn(["-m", "services.terrain.sim_sensor", "--connect", router.endpoint, "--namespace", ns,
                        "--scenario", "flat", "--rate", "10"], stdout=subprocess.DEVNULL)
        st = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            st = request_once(session, f"{ns}/terrain/status", timeout=10.0)  # a loaded machine: fusing, saving
            if st["scans_fused"] >= 16:
                break
            time.sleep(0.2)
        assert st and st["scans_fused"] >= 16, st
        replica = TerrainReplica(session, ns)
        try:
            assert replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
            terrain = replica.snapshot()
        finally:
            replica.close()
        for name in ("rtr", "thormang3", "small_humanoid"):  # a first plan, with room for a loaded machine
            assert_walkable(params, name, plan(params, name, terrain, (3.0, 0.0, 0.0), max_planning_time=20.0),
                            terrain, (3.0, 0.0, 0.0))
    finally:
        if sensor is not None:
            stop(sensor)
        stop(svc)
        session.close()


def test_a_start_ringed_by_unscanned_ground_says_so(params):
    """The issue's symptom, reproduced on purpose: flat ground scanned everywhere but within 0.5 m of the feet.
    thormang3 cannot get out, and the answer says which limit holds it."""
    terrain = rasterize(World([ground()]), 0.02, (-1.0, 3.0), (-1.5, 1.5))
    rows, cols = (a.ravel() for a in np.mgrid[0:terrain.shape[0], 0:terrain.shape[1]])
    cx, cy = terrain.cell_centers(rows, cols)
    blind = np.hypot(cx, cy) < 0.5
    terrain.height[rows[blind], cols[blind]] = np.nan
    res = plan(params, "thormang3", terrain, (2.0, 0.0, 0.0))
    assert res.status == ErrorCode.NO_SOLUTION and res.stats["expansions"] <= 1
    m = re.search(r"none of the (\d+) first steps from the start is valid: (\d+) have more than 25% of the sole "
                  r"over unscanned ground", res.message)
    assert m and m.group(1) == m.group(2), res.message
    soles = (np.abs(cx) <= 0.11) & (np.abs(np.abs(cy) - 0.1085) <= 0.075)
    terrain.height[rows[soles], cols[soles]] = 0.0  # the ground the robot stands on is known: it can shuffle
    res = plan(params, "thormang3", terrain, (2.0, 0.0, 0.0))
    assert res.status == ErrorCode.NO_SOLUTION and res.stats["expansions"] > 1
    m = re.search(r"(\d\.\d\d) m of the ground from \((\d\.\d\d), 0.00\) has not been scanned", res.message)
    assert m and float(m.group(1)) > 0.13 and float(m.group(2)) < 0.5, res.message
    assert "more than thormang3's longest step, 0.13 m" in res.message
