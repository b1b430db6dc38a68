"""Supervised workers: a dead worker is noticed (token withdrawn, exit code 70), one bad message stops nothing."""
import argparse
import subprocess
import threading
import time

import numpy as np
import pytest
import zenoh

from common.model import codec
from common.runtime.client import request_once
from common.runtime.service import Service
from common.runtime.supervise import EXIT_WORKER_DIED, Faults
from common.runtime.zenoh_session import session_options
from tests.procs import spawn, stop, wait_alive

pytestmark = pytest.mark.timeout(90)


def alive(session, key) -> bool:
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))


def run_in_thread(svc):
    out = {}

    def body():
        try:
            svc.run()
            out["code"] = 0
        except SystemExit as e:
            out["code"] = e.code
    t = threading.Thread(target=body, daemon=True)
    t.start()
    return t, out


def opts(router, ns):
    return session_options(connect=router.endpoint, mode="peer", namespace=ns)


def test_a_dead_worker_withdraws_the_token_and_fails_the_service(router):
    svc = Service("sup_dead", opts(router, "sup1"))
    go = threading.Event()

    def work():
        go.wait(10)
        raise RuntimeError("boom in the worker")

    svc.worker("w", work)
    t, out = run_in_thread(svc)
    obs = router.session(namespace="sup1")
    try:
        wait_alive(obs, "sup1/alive/sup_dead")
        go.set()
        t.join(10)
        assert not t.is_alive(), "the service must end when its worker dies"
        assert out["code"] == EXIT_WORKER_DIED
        assert "boom in the worker" in svc.failure
        assert not alive(obs, "sup1/alive/sup_dead")
    finally:
        obs.close()


def test_a_hung_worker_fails_the_service_like_a_dead_one(router):
    svc = Service("sup_hung", opts(router, "sup5"))
    release = threading.Event()

    def work():
        while not svc.stopping:
            with svc.busy("w", 0.5, "a stuck job"):
                release.wait(30)  # a deadlock, as far as anyone can tell from outside

    svc.worker("w", work)
    t, out = run_in_thread(svc)
    obs = router.session(namespace="sup5")
    try:
        wait_alive(obs, "sup5/alive/sup_hung")
        t.join(10)
        assert not t.is_alive(), "a hung worker must end the service"
        assert out["code"] == EXIT_WORKER_DIED
        assert "hung: a stuck job has run for" in svc.failure
        assert svc.health()["workers"]["w"]["state"] == "hung"
        assert not alive(obs, "sup5/alive/sup_hung")
    finally:
        release.set()
        obs.close()


def test_busy_work_within_its_limit_is_not_hung():
    from common.runtime.supervise import Supervisor
    failed, stop = [], threading.Event()
    sup = Supervisor("x", stop.is_set, failed.append)
    done = threading.Event()

    def work():
        for _ in range(6):
            with sup.busy("w", 0.4, "short job"):
                time.sleep(0.2)
        done.wait(5)

    sup.start("w", work)
    time.sleep(1.6)
    assert failed == [] and sup.snapshot()["w"]["state"] == "running"
    stop.set()
    done.set()


def test_a_worker_that_returns_early_also_fails_the_service(router):
    svc = Service("sup_ret", opts(router, "sup2"))
    svc.worker("w", lambda: None)
    t, out = run_in_thread(svc)
    t.join(10)
    assert out["code"] == EXIT_WORKER_DIED and "returned" in svc.failure


def test_a_restartable_worker_is_restarted_in_place(router):
    svc = Service("sup_re", opts(router, "sup3"))
    runs = []

    def work():
        runs.append(1)
        if len(runs) <= 2:
            raise ValueError("transient")
        while not svc.wait(0.05):
            pass

    svc.worker("w", work, restart=True)
    t, out = run_in_thread(svc)
    deadline = time.monotonic() + 10
    while len(runs) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    h = svc.health()
    assert h["workers"]["w"]["restarts"] == 2 and h["workers"]["w"]["state"] == "running"
    assert svc.failure is None
    svc.stop()
    t.join(10)
    assert out["code"] == 0


def test_message_faults_are_counted_not_fatal():
    f = Faults("x")
    for i in range(100):
        with f.boundary("k"):
            raise KeyError(i)
    snap = f.snapshot()
    assert snap["total"] == 100 and snap["by_key"] == {"k": 100} and "KeyError" in snap["last"]["error"]


def test_planner_worker_death_is_noticed(router):
    from services.planner.service import PlannerService
    args = argparse.Namespace(connect=[router.endpoint], listen=[], namespace="sup4", zenoh_config=None,
                              rerun=["off"], mode="peer", params="default", queue_size=2, feedback_rate=10.0)
    planner = PlannerService(args)

    class Broken:
        def get(self, timeout=None):
            raise RuntimeError("queue corrupted")

    t, out = run_in_thread(planner.svc)
    obs = router.session(namespace="sup4")
    try:
        wait_alive(obs, "sup4/alive/planner")
        planner._jobs = Broken()
        t.join(10)
        assert out.get("code") == EXIT_WORKER_DIED and "planner-worker" in planner.svc.failure
        assert not alive(obs, "sup4/alive/planner")
    finally:
        obs.close()


def test_deep_json_on_terrain_points_does_not_stop_fusion(router):
    """The issue's finding 1: one ``b"[" * 50000`` sample killed the fuse thread for good."""
    from services.terrain.sim_sensor import SimSensor
    ns = "sup5"
    proc = spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", ns],
                 stdout=subprocess.DEVNULL)
    s = router.session(namespace=ns)
    try:
        wait_alive(s, f"{ns}/alive/terrain")
        pub = s.declare_publisher(f"{ns}/terrain/points", congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        for _ in range(3):
            pub.put(b"[" * 50000, encoding=zenoh.Encoding("application/json"))
            pub.put(b"\x91" * 50000, encoding=zenoh.Encoding("application/msgpack"))
        sensor = SimSensor("flat")
        sensor.set_feet((0.0, 0.0, 0.0))
        pub.put(codec.encode(sensor.step()))
        deadline = time.monotonic() + 30
        st = {}
        while time.monotonic() < deadline:
            st = request_once(s, f"{ns}/terrain/status", timeout=5.0)
            if st["scans_fused"] >= 1:
                break
            time.sleep(0.2)
        assert st["scans_fused"] >= 1, st
        assert st["rejected_scans"] + st["dropped_scans"] + st["health"]["faults"]["total"] >= 6, st
        assert st["health"]["workers"]["terrain-fuse"]["state"] == "running"
        assert np.isfinite(st["version"]) and proc.poll() is None
    finally:
        s.close()
        stop(proc)
