"""The planner and params services over real Zenoh, each in its own process."""
import json
import threading
import time

import msgpack
import pytest

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from tests.procs import spawn, stop, wait_alive

NS = "pltest"
ENDPOINT: dict = {}


def start_feet() -> Feet:
    return Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)


def request(goal=(2.0, 0.0, 0.0), **kw) -> dict:
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], 0.0, yaw=goal[2]), start=start_feet(), mode="2d",
                          max_planning_time=kw.pop("time", 1.0), **kw)
    return req.to_dict()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from tests.procs import Router
    router = Router()
    state = tmp_path_factory.mktemp("state")
    procs = [spawn(["-m", "services.params", "--connect", router.endpoint, "--namespace", NS,
                    "--state-dir", str(state / "params")]),
             spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", NS, "--queue-size", "2"])]
    session = router.session()
    ENDPOINT["ep"] = router.endpoint
    wait_alive(session, f"{NS}/alive/params")
    wait_alive(session, f"{NS}/alive/planner")
    yield session, FootstepClient(session, NS)
    session.close()
    for p in procs:
        stop(p)
    router.stop()


def test_plan_round_trip_with_feedback(stack):
    _, client = stack
    feedback = []
    req = request(id="rt-1", time=0.5)
    res = client.plan(req, on_feedback=feedback.append)
    plan = res["plan"]
    assert plan["id"] == "rt-1" and len(plan["steps"]) >= 5
    last = Pose.from_dict(plan["steps"][-1]["foot"]["pose"])
    assert abs(last.x - 2.0) < 0.1
    assert plan["parameter_set"] == "default"
    assert res["stats"]["expansions"] > 0
    assert any("plan" in f and f["plan"]["steps"] for f in feedback), "the best plan so far is published while planning"


def test_plain_json_client_gets_json_plan(stack):
    session, _ = stack
    body = json.dumps({"goal": {"position": [1.5, 0.0, 0.0], "orientation": [0, 0, 0, 1]},
                       "start": start_feet().to_dict(), "mode": "2d", "max_planning_time": 0.5})
    replies = list(session.get(f"{NS}/planner/plan", payload=body, timeout=10))
    assert replies[0].ok is not None, replies[0].err.payload.to_string()
    out = json.loads(replies[0].ok.payload.to_string())
    assert out["ok"] is True and out["plan"]["steps"]


def test_bad_input_on_every_queryable(stack):
    session, client = stack
    cases = {
        "planner/plan": [b"\xc1\xc1", msgpack.packb({"start": start_feet().to_dict()}),
                         msgpack.packb({**request(), "max_planning_time": "soon"}),
                         codec.encode({**request(), "goal": {"position": [float("nan"), 0, 0]}}),
                         msgpack.packb({**request(), "parameter_set": "no_such_set"})],
        "planner/cancel": [b"\xc1", msgpack.packb({"id": 3}), msgpack.packb({})],
        "planner/edit_step": [b"\xc1", msgpack.packb({"index": 0})],
        "planner/update_plan": [msgpack.packb({"plan": {"steps": "none"}})],
        "planner/stitch": [msgpack.packb({"plan": {"steps": []}})],
    }
    for key, payloads in cases.items():
        for p in payloads:
            r = list(session.get(f"{NS}/{key}", payload=p, timeout=10))
            assert r and r[0].err is not None, (key, p)
            err = codec.decode(r[0].err.payload.to_bytes(), str(r[0].err.encoding))[0]["error"]
            assert err["code"] in ("INVALID_REQUEST", "INVALID_PARAMETERS"), (key, err)
            assert err["message"]
    r = list(session.get(f"{NS}/planner/plan", payload=b"{" + b" " * (17 * 1024 * 1024), timeout=10))
    assert "exceeds" in json.loads(r[0].err.payload.to_bytes())["error"]["message"]
    assert client.plan(request(time=0.3))["ok"]


def test_cancel_stops_a_long_plan(stack):
    _, client = stack
    req = request(goal=(15.0, 8.0, 2.0), id="long-1", time=20.0)
    req["first_solution_only"] = False
    out: dict = {}

    def run():
        try:
            out["res"] = client.plan(req, timeout=30)
        except ServiceError as e:
            out["err"] = e

    t = threading.Thread(target=run)
    t0 = time.monotonic()
    t.start()
    time.sleep(0.8)
    assert client.request("planner/cancel", {"id": "long-1"})["cancelled"]
    t.join(15)
    assert "err" in out and out["err"].code == ErrorCode.CANCELLED
    assert time.monotonic() - t0 < 10


def test_queue_overflow_gets_busy(stack):
    """With one plan running and the queue (2) full, more requests get BUSY at once; none is lost: every request
    gets exactly one answer, and each one the queue took is answered by the planner (a plan, or its own TIMEOUT
    when a loaded machine leaves the far goal unreached), never left to the client's timeout."""
    _, client = stack
    answers: dict[int, object] = {}

    def run(i):
        try:
            answers[i] = client.plan(request(goal=(15.0, 8.0, 2.0), id=f"busy-{i}", time=1.5), timeout=30)
        except ServiceError as e:
            answers[i] = e

    threads = [threading.Thread(target=run, args=(i,)) for i in range(6)]
    for th in threads:
        th.start()
        time.sleep(0.05)
    for th in threads:
        th.join(40)
    assert sorted(answers) == list(range(6)), answers
    busy = [i for i, a in answers.items() if isinstance(a, ServiceError) and a.code == ErrorCode.BUSY]
    taken = {i: a for i, a in answers.items() if i not in busy}
    assert busy, answers
    assert 1 <= len(taken) <= 3, answers
    for i, a in taken.items():
        if isinstance(a, ServiceError):
            assert a.code == ErrorCode.TIMEOUT and a.message.startswith("no plan found within"), (i, a)
        else:
            assert a["plan"]["id"] == f"busy-{i}" and a["stats"]["queue_time"] >= 0
    deadline = time.monotonic() + 10  # the worker clears its running request just after the reply went out
    while (status := client.request("planner/status"))["running"] is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert status["running"] is None and status["queued"] == [], status


def test_edit_step_reports_unreachable_and_back(stack):
    _, client = stack
    plan = client.plan(request(goal=(1.5, 0.0, 0.0), time=0.5))["plan"]
    k = len(plan["steps"]) // 2
    orig = plan["steps"][k]["foot"]["pose"]
    far = {"position": [orig["position"][0] + 1.0, orig["position"][1], orig["position"][2]],
           "orientation": orig["orientation"]}
    out = client.request("planner/edit_step", {"plan": plan, "index": plan["steps"][k]["index"], "pose": far})
    edited = {s["index"]: s for s in out["plan"]["steps"]}
    assert edited[plan["steps"][k]["index"]]["valid"] is False
    back = client.request("planner/edit_step", {"plan": out["plan"], "index": plan["steps"][k]["index"], "pose": orig})
    assert all(s["valid"] for s in back["plan"]["steps"])


def test_activating_rtr_mid_stream_fails_nothing_and_switches_policy(stack):
    _, client = stack
    goal = (1.0, 1.0, 1.2)
    base = len(client.plan(request(goal=goal, time=0.5))["plan"]["steps"])
    counts, errors = [], []
    stop_flag = threading.Event()

    def stream():
        while not stop_flag.is_set():
            try:
                res = client.plan(request(goal=goal, time=0.3))
                counts.append((time.monotonic(), len(res["plan"]["steps"]), res["plan"]["parameter_set"]))
            except ServiceError as e:
                errors.append(e)

    t = threading.Thread(target=stream)
    t.start()
    time.sleep(1.0)
    t_act = time.monotonic()
    client.request("params/activate", {"role": "planner", "name": "rtr"})
    time.sleep(2.5)
    stop_flag.set()
    t.join(20)
    client.request("params/activate", {"role": "planner", "name": "default"})
    assert not errors, errors
    first = next((i for i, c in enumerate(counts) if c[2] == "rtr"), None)
    assert first is not None and counts[first][0] < t_act + 2.0, counts  # swapped between two requests, soon
    after = counts[first:]  # and never back: every plan from then on is rtr's
    assert all(c[2] == "rtr" for c in after), after
    assert all(c[1] > base for c in after), (base, after)


def _cli(stack_router, *args):
    import subprocess
    import sys

    from tests.procs import ROOT
    return subprocess.run([sys.executable, "-m", "common.apps.cli", *args, "--connect", stack_router, "--namespace", NS],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_plan_and_params_command_lines(stack):
    session, client = stack
    ep = ENDPOINT["ep"]
    r = _cli(ep, "plan", "--goal", "1.5", "0", "0", "--start", "0", "0", "0", "--plan-mode", "2d", "--time", "0.3")
    assert r.returncode == 0, r.stderr
    assert "idx  leg" in r.stdout and "steps, cost" in r.stdout
    r = _cli(ep, "plan", "--goal", "1.5", "0", "0", "--start", "0", "0", "0", "--plan-mode", "2d", "--json")
    out = json.loads(r.stdout)
    assert out["ok"] and Pose.from_dict(out["plan"]["steps"][-1]["foot"]["pose"]).x == pytest.approx(1.5, abs=0.1)
    r = _cli(ep, "params", "list")
    assert r.returncode == 0 and "rtr" in r.stdout and "planner" in r.stdout
    r = _cli(ep, "params", "show", "rtr")
    assert "plugin_set: rtr" in r.stdout
    r = _cli(ep, "params", "show", "nope")
    assert r.returncode == 1 and "NOT_FOUND" in r.stderr
    r = _cli(ep, "plan", "--goal", "1", "0", "0", "--params", "nope")
    assert r.returncode == 1 and "INVALID_PARAMETERS" in r.stderr


def test_replan_from_and_to_a_step_keeps_the_rest(stack):
    _, client = stack
    plan = client.plan(request(goal=(2.5, 0.0, 0.0), time=0.5))["plan"]
    n = len(plan["steps"])
    k = 2
    plan["steps"][k]["locked"] = True
    out = client.request("planner/replan", {"plan": plan, "from_index": k, "goal": Pose.from_xyz_rpy(2.5, 1.0, 0.0)
                                            .to_dict(), "mode": "2d", "max_planning_time": 0.5}, timeout=15)
    new = out["plan"]["steps"]
    assert [s["foot"] for s in new[:k + 1]] == [s["foot"] for s in plan["steps"][:k + 1]]
    assert new[k]["locked"] is True
    assert [s["index"] for s in new] == list(range(len(new)))
    assert Pose.from_dict(new[-1]["foot"]["pose"]).y == pytest.approx(1.0, abs=0.15)
    assert all(s["modified"] for s in new[k + 1:])

    with pytest.raises(ServiceError) as e:
        client.request("planner/replan", {"plan": plan, "from_index": 0, "to_index": n - 1, "mode": "2d"})
    assert e.value.code == ErrorCode.INVALID_REQUEST and "locked" in e.value.message
    with pytest.raises(ServiceError) as e:
        client.request("planner/replan", {"plan": plan, "from_index": 99, "mode": "2d"})
    assert e.value.path == "/from_index"


def test_update_plan_and_stitch(stack):
    _, client = stack
    plan = client.plan(request(goal=(2.0, 0.0, 0.0), time=0.5))["plan"]
    out = client.request("planner/update_plan", {"plan": plan, "modes": ["validity", "cost"]})
    assert out["valid"] is True and out["invalid_steps"] == []
    assert out["cost"] == pytest.approx(plan["cost"], rel=0.05)
    broken = json.loads(json.dumps(plan))
    broken["steps"][3]["foot"]["pose"]["position"][1] += 0.6
    out = client.request("planner/update_plan", {"plan": broken, "modes": ["validity"]})
    assert out["valid"] is False and broken["steps"][3]["index"] in out["invalid_steps"]

    shifted = json.loads(json.dumps(plan))
    for s in shifted["steps"]:
        s["foot"]["pose"]["position"][0] += 5.0   # the same walk made in a frame 5 m away
    pivot = plan["steps"][2]["index"]
    out = client.request("planner/stitch", {"plan": plan, "new_plan": shifted, "pivot": pivot})
    steps = out["plan"]["steps"]
    assert [s["index"] for s in steps] == [s["index"] for s in plan["steps"]]
    for a, b in zip(steps, plan["steps"]):
        assert a["foot"]["pose"]["position"] == pytest.approx(b["foot"]["pose"]["position"], abs=1e-6)


def test_3d_plan_before_the_first_terrain_map_waits_then_errs_clearly(stack):
    """No terrain service: a 3D request is refused with INVALID_TERRAIN_MODEL after at most half its budget, not
    planned on an empty map; once a terrain map answers while a request waits, that request plans on it."""
    import zenoh

    from common.sim.worlds import make_world, rasterize
    session, client = stack
    req = {**request(goal=(1.0, 0.0, 0.0), id="t3d-none", time=1.0), "mode": "3d"}
    with pytest.raises(ServiceError) as e:
        client.plan(req, timeout=20)
    assert e.value.code == ErrorCode.INVALID_TERRAIN_MODEL and "no terrain map yet" in e.value.message
    assert client.plan(request(time=0.3))["ok"], "2D planning does not need the map"

    terrain = rasterize(make_world("flat"), 0.02, (-1.5, 3.0), (-1.5, 1.5))
    snapshot = codec.encode(terrain.tile_update(0))
    out: dict = {}

    def run():
        try:
            out["res"] = client.plan({**req, "id": "t3d-later", "max_planning_time": 8.0}, timeout=30)
        except ServiceError as err:
            out["err"] = err

    t = threading.Thread(target=run)
    t.start()
    time.sleep(0.5)
    qable = session.declare_queryable(f"{NS}/terrain/map", lambda q: q.reply(
        q.key_expr, snapshot, encoding=zenoh.Encoding(codec.ENCODING_MSGPACK)))
    try:
        t.join(30)
    finally:
        qable.undeclare()
    assert "res" in out, out
    assert out["res"]["plan"]["terrain_version"] == terrain.version
    assert out["res"]["stats"]["terrain_wait"] > 0


def test_the_worker_gives_the_free_heap_back_after_a_plan(stack):
    from common.runtime.heap import release_free_heap
    if not release_free_heap():
        pytest.skip("no glibc malloc_trim here")
    _, client = stack
    before = client.request("planner/status", timeout=5.0)["heap"]["trims"]
    client.plan(request(id="heap-1", time=0.5))
    deadline = time.monotonic() + 5.0
    heap = client.request("planner/status", timeout=5.0)["heap"]
    while heap["trims"] <= before and time.monotonic() < deadline:
        time.sleep(0.05)
        heap = client.request("planner/status", timeout=5.0)["heap"]
    assert heap["trims"] > before and heap["last_ms"] < 200.0, heap


def test_the_idle_worker_gives_back_what_a_concurrent_request_freed(stack):
    from common.runtime.heap import release_free_heap
    if not release_free_heap():
        pytest.skip("no glibc malloc_trim here")
    _, client = stack
    before = client.request("planner/status", timeout=5.0)["heap"]["trims"]
    goal = Pose.from_xyz_rpy(1.0, 0.0, 0.0)
    reply = client.request("planner/check_goal", {"start": start_feet().to_dict(), "goals": [goal.to_dict()],
                                                  "mode": "2d"}, timeout=5.0)
    assert reply["results"][0]["ok"], reply
    deadline = time.monotonic() + 5.0
    while (trims := client.request("planner/status", timeout=5.0)["heap"]["trims"]) <= before \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    assert trims > before
