"""``planner/body_path`` through the real terrain and planner services, each in its own process: a goal in a
closed pen is answered NO_PATH (ENCLOSED) well within half a second, the result is published, bad input is
refused, and a plan request with two waypoints passes both."""
from __future__ import annotations

import subprocess
import threading
import time

import msgpack
import numpy as np
import pytest

from common.model import codec
from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from common.sim.worlds import make_world, rasterize
from services.terrain.map_store import save_map
from tests.procs import Router, spawn, stop, wait_alive

NS = "bptest"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    state = tmp_path_factory.mktemp("terrain")
    save_map(rasterize(make_world("pen_goal"), 0.02, (-4.0, 12.0), (-6.0, 6.0)), state / "map.fmap")
    router = Router()
    procs = [spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", NS, "--state-dir",
                    str(state)], stdout=subprocess.DEVNULL),
             spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", NS])]
    session = router.session()
    try:
        wait_alive(session, f"{NS}/alive/terrain", timeout=180.0)
        wait_alive(session, f"{NS}/alive/planner", timeout=180.0)
        client = FootstepClient(session, NS)
        deadline = time.monotonic() + 30.0
        while client.request("planner/status")["terrain_version"] <= 0:
            assert time.monotonic() < deadline, "the planner's replica never got the pen map"
            time.sleep(0.2)
        yield session, client
    finally:
        session.close()
        for p in procs:
            stop(p)
        router.stop()


def pose(x: float, y: float, yaw: float = 0.0) -> dict:
    return Pose.from_xyz_rpy(x, y, 0.0, yaw=yaw).to_dict()


def test_a_goal_in_a_closed_pen_is_answered_no_path_within_half_a_second(stack):
    session, client = stack
    published: list[dict] = []
    sub = session.declare_subscriber(f"{NS}/planner/body_path/result",
                                     lambda s: published.append(codec.decode(s.payload.to_bytes(), str(s.encoding))[0]))
    try:
        client.request("planner/body_path", {"start": pose(0.0, 0.0), "goal": pose(1.0, 0.0)})  # connection warm
        t0 = time.monotonic()
        out = client.request("planner/body_path", {"id": "pen", "start": pose(0.0, 0.0), "goal": pose(3.0, 0.0)})
        took = time.monotonic() - t0
        assert (out["status"], out["reason_code"], out["id"]) == ("NO_PATH", "ENCLOSED", "pen"), out
        assert took < 0.5, f"round trip {took:.3f} s"
        assert out["terrain_version"] > 0 and out["elapsed_ms"] < 500 and len(out["path"]) >= 2
        deadline = time.monotonic() + 5.0
        while not any(p.get("id") == "pen" for p in published) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any(p.get("id") == "pen" and p["reason_code"] == "ENCLOSED" for p in published)
        around = client.request("planner/body_path", {"start": pose(0.0, 0.0), "goal": pose(5.0, 0.0)})
        assert around["status"] == "FOUND" and around["length_m"] > 5.0, around
    finally:
        sub.undeclare()


def test_the_query_refuses_bad_input(stack):
    session, client = stack
    bad = [b"\xc1\xc1", msgpack.packb({"start": pose(0, 0)}), msgpack.packb({"goal": {"position": [1, 2]}}),
           msgpack.packb({"goal": pose(1, 0), "max_time": -1.0}), msgpack.packb({"goal": pose(1, 0), "speed": 3}),
           msgpack.packb({"goal": pose(1, 0), "waypoints": [pose(0, 0)] * 51}),
           msgpack.packb({"goal": pose(1, 0), "start": pose(0, 0), "parameter_set": "no_such_set"}),
           codec.encode({"goal": {"position": [float("nan"), 0.0, 0.0]}}),
           msgpack.packb({"goal": {"position": [1.0, 0.0, 0.0], "orientation": [0, 0, 0, 0]}, "start": pose(0, 0)})]
    for payload in bad:
        r = list(session.get(f"{NS}/planner/body_path", payload=payload, timeout=10))
        assert r and r[0].err is not None, payload
        err = codec.decode(r[0].err.payload.to_bytes(), str(r[0].err.encoding))[0]["error"]
        assert err["code"] in ("INVALID_REQUEST", "INVALID_PARAMETERS"), (payload, err)
    with pytest.raises(ServiceError) as e:  # no start given and no robot/feet heard yet
        client.request("planner/body_path", {"goal": pose(1.0, 0.0)})
    assert e.value.code.value == "INVALID_START"


def test_a_plan_request_with_two_waypoints_passes_both(stack):
    _, client = stack
    waypoints = [Pose.from_xyz_rpy(0.8, 0.6, 0.0), Pose.from_xyz_rpy(1.4, -0.6, 0.0)]
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(1.8, 0.0, 0.0), start=Feet.from_pose(Pose(), 0.22),
                          waypoints=waypoints, max_planning_time=4.0, first_solution_only=True)
    res = client.plan(req, timeout=30)
    steps = res["plan"]["steps"]
    reached = res["plan"]["data"]["waypoint_steps"]
    assert len(reached) == 2 and reached[0] < reached[1] < len(steps) - 1
    for w, i in zip(waypoints, reached):
        mid = 0.5 * (np.array(steps[i]["foot"]["pose"]["position"][:2]) +
                     np.array(steps[i - 1]["foot"]["pose"]["position"][:2]))
        assert np.hypot(*(mid - w.position[:2])) < 0.1, (w.position, mid)
    legs = [s["foot"]["leg"] for s in steps]
    assert all(a != b for a, b in zip(legs, legs[1:]))


def test_a_body_path_query_runs_beside_a_long_plan(stack):
    """The query does not wait behind a running plan."""
    _, client = stack
    long = StepPlanRequest(goal=Pose.from_xyz_rpy(10.0, 4.0, 0.0), start=Feet.from_pose(Pose(), 0.22), id="long",
                           max_planning_time=3.0)
    t = threading.Thread(target=lambda: client.plan(long, timeout=30), daemon=True)
    t.start()
    time.sleep(0.5)
    t0 = time.monotonic()
    out = client.request("planner/body_path", {"start": pose(0.0, 0.0), "goal": pose(6.0, 2.0)})
    assert out["status"] == "FOUND" and time.monotonic() - t0 < 0.5
    t.join(30)
