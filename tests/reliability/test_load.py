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
        st = FootstepClient(s, "load").request("planner/status")
        assert st["running"] is None and st["queued"] == [] and st["health"]["faults"]["total"] == 0
    finally:
        s.close()
        stop(proc)
        router.stop()
