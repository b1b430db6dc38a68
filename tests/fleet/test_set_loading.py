"""Caches are not state: a planner with an empty state directory finds the shipped step tables in the shared cache;
a request for a set whose tables are not built yet says what it waits for and is answered within its budget
plus 1 s (BUSY with retry_after, or the plan), never after the 30 s a build takes."""
import shutil
import time
from pathlib import Path

import pytest

from common.model import codec
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.runtime.client import request_once
from common.runtime.state import cache_root
from services.planner.heuristic.step_table import default_cache_dir
from tests.procs import spawn, stop, wait_alive

pytestmark = pytest.mark.timeout(240)


def walk_request(set_name: str, budget: float, rid: str) -> dict:
    from services.planner.core.plugin_types import Robot
    sep = Robot.from_params(parameter_sets()[set_name]).separation
    return StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), sep),
                           mode="2d", max_planning_time=budget, parameter_set=set_name, id=rid).to_dict()


def ask(session, key, req, timeout=60.0):
    """(seconds until the reply, ok?, decoded body) of one request."""
    t0 = time.monotonic()
    r = next(iter(session.get(key, payload=codec.encode(req), timeout=timeout)))
    took = time.monotonic() - t0
    if r.ok is not None:
        return took, True, codec.decode(r.ok.payload.to_bytes())[0]
    return took, False, codec.decode(r.err.payload.to_bytes())[0]


def follow_feedback(session, ns):
    got = []
    sub = session.declare_subscriber(f"{ns}/planner/feedback",
                                     lambda s: got.append(codec.decode(s.payload.to_bytes())[0]))
    return sub, got


def tables_of(set_name: str) -> list[str]:
    """The file names of the step tables ``set_name``'s load reads (from the shared cache, where setup built them)."""
    from services.planner.heuristic import step_table, table_cache
    from services.planner.planner import Planner
    names: list[str] = []
    load_or_compute = step_table.StepTable.load_or_compute

    def record(spec, cache_dir, compute_missing=True):
        names.append(f"step_table-{spec.key()}.npy")
        return load_or_compute(spec, cache_dir, compute_missing)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(table_cache, "_TABLES", {})
        mp.setattr(step_table.StepTable, "load_or_compute", staticmethod(record))
        Planner().load(parameter_sets()[set_name])
    return names


def copy_tables_of(set_name: str, into: Path) -> None:
    into.mkdir(parents=True, exist_ok=True)
    for name in tables_of(set_name):
        shutil.copy2(default_cache_dir() / name, into / name)


def test_empty_state_dir_finds_the_shipped_tables(router, tmp_path):
    ns = "tables"
    cache = default_cache_dir()
    before = sorted(p.name for p in cache.glob("step_table-*.npy"))
    assert before, "setup builds the shipped robots' step tables (python -m services.planner.precompile)"
    state = tmp_path / "fresh-state"
    proc = spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", ns],
                 env={"FOOTSTEP_STATE_DIR": str(state)})
    session = router.session()
    try:
        wait_alive(session, f"{ns}/alive/planner", 90)
        took, ok, body = ask(session, f"{ns}/planner/plan", walk_request("thormang3", 5.0, "t3"))
        assert ok, body
        assert body["plan"]["parameter_set"] == "thormang3" and len(body["plan"]["steps"]) >= 4
        assert took < 5.0 + 1.0, took
        # nothing was built: the tables came from the cache, and the state directory holds no table
        assert sorted(p.name for p in cache.glob("step_table-*.npy")) == before
        assert not state.exists() or not list(state.rglob("step_table-*"))
    finally:
        session.close()
        stop(proc)


def test_a_set_that_is_not_loaded_is_answered_within_its_budget_with_feedback(router, tmp_path):
    ns = "coldset"
    empty_cache = tmp_path / "cache"
    # no step tables of thormang3, but the compiled kernels the rest of the suite shares and the start set's
    # tables: this test is about loading another set, and compiling every kernel again would add a minute,
    # building the start set's tables at start 12 s
    empty_cache.mkdir()
    (empty_cache / "numba").symlink_to(cache_root() / "numba", target_is_directory=True)
    copy_tables_of("default", empty_cache / "step_tables")
    assert not set(tables_of("thormang3")) & {p.name for p in (empty_cache / "step_tables").iterdir()}
    proc = spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", ns],
                 env={"FOOTSTEP_CACHE_DIR": str(empty_cache)})
    session = router.session()
    sub, feedback = follow_feedback(session, ns)
    try:
        wait_alive(session, f"{ns}/alive/planner", 180)  # the start set's tables are built first, at start
        budget = 2.0
        took, ok, body = ask(session, f"{ns}/planner/plan", walk_request("thormang3", budget, "cold-1"))
        assert took <= budget + 1.0, (took, body)
        if not ok:  # the usual case: thormang3's tables take ~30 s to build on 2 cores
            assert body["error"]["code"] == "BUSY" and body["retry_after"] >= 1.0, body
            assert "thormang3" in body["error"]["message"] and "retry after" in body["error"]["message"]
        waits = [f for f in feedback if f.get("id") == "cold-1" and "loading" in f]
        assert waits, feedback
        assert waits[0]["message"].startswith("loading thormang3: building step tables, about ")
        assert waits[0]["loading"]["parameter_set"] == "thormang3"
        # the worker is not held: a request for the running set is answered meanwhile
        took, ok, body = ask(session, f"{ns}/planner/plan", walk_request("default", 1.0, "warm-1"))
        assert ok and took < 1.0 + 1.0, (took, body)
        # a second request for the loading set waits its own budget again, no longer
        took, ok, body = ask(session, f"{ns}/planner/plan", walk_request("thormang3", 1.0, "cold-2"))
        assert took <= 1.0 + 1.0, (took, body)
        # activating it (a param-set message) does not hold the worker either: the swap waits for the load
        ps = parameter_sets()["thormang3"]
        session.put(f"{ns}/params/active/planner", codec.encode({"role": "planner", "parameter_set": ps.to_dict(),
                                                                  "stamp": time.time()}))
        time.sleep(0.5)
        took, ok, body = ask(session, f"{ns}/planner/plan", walk_request("default", 1.0, "warm-2"))
        assert ok and took < 1.0 + 1.0, (took, body)
        st = request_once(session, f"{ns}/planner/status", timeout=5.0)
        assert st["parameter_set"] == "default"  # not applied before it is loaded
    finally:
        sub.undeclare()
        session.close()
        stop(proc)
