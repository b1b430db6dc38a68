"""Load: 100 concurrent plan requests are each answered, with a plan or BUSY, and none is lost."""
import pytest

from common.runtime.client import FootstepClient
from tests.procs import Router, spawn, stop, wait_alive
from tests.reliability.load import concurrent_plans
from tests.reliability.payloads import plan_request

pytestmark = pytest.mark.timeout(120)


def test_100_concurrent_plan_requests_get_a_plan_or_busy():
    router = Router()
    proc = spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", "load", "--queue-size", "4"])
    s = router.session(namespace="load")
    try:
        wait_alive(s, "load/alive/planner")
        out = concurrent_plans(FootstepClient(s, "load"), plan_request(time_budget=2.0), 100)
        print("\nload:", out)
        assert out["lost"] == 0 and out["answered"] == 100
        assert set(out["counts"]) <= {"plan", "BUSY"}, out["counts"]
        assert out["counts"].get("plan", 0) >= 5, "the running request and the queued ones are planned"
        import time
        deadline = time.monotonic() + 5  # the worker clears "running" just after its last reply
        while (st := FootstepClient(s, "load").request("planner/status"))["running"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert st["running"] is None and st["queued"] == [] and st["health"]["faults"]["total"] == 0, st
    finally:
        s.close()
        stop(proc)
        router.stop()


def test_a_flood_of_slow_concurrent_requests_is_bounded_and_all_answered(router):
    import threading
    import time

    from common.model.errors import ServiceError
    from common.runtime.client import request_once
    from common.runtime.service import MAX_IN_FLIGHT, Service
    from common.runtime.zenoh_session import session_options

    svc = Service("slow", session_options(connect=router.endpoint, mode="peer", namespace="flood"))
    release = threading.Event()
    svc.queryable("slow/op", lambda req, q: (release.wait(10), {"ok": True})[1], concurrent=True)
    svc.announce()
    s = router.session(namespace="flood")
    try:
        wait_alive(s, "flood/alive/slow")
        n = MAX_IN_FLIGHT + 40
        out: list[str] = []

        def one():
            try:
                request_once(s, "flood/slow/op", {}, timeout=20)
                out.append("ok")
            except ServiceError as e:
                out.append(e.code.value)

        threads = [threading.Thread(target=one) for _ in range(n)]
        for t in threads:
            t.start()
        deadline = time.monotonic() + 10
        while out.count("BUSY") < n - MAX_IN_FLIGHT and time.monotonic() < deadline:
            time.sleep(0.05)
        release.set()
        for t in threads:
            t.join(30)
        assert len(out) == n and out.count("BUSY") == n - MAX_IN_FLIGHT and out.count("ok") == MAX_IN_FLIGHT, out
    finally:
        s.close()
        svc.close()
