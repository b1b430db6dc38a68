"""Bounded memory (issue finding 3): the planner's RSS plateaus under a stream of (mostly bad) requests."""
import itertools

import msgpack
import pytest
import zenoh

from benchmarks.stats import rss_mb
from tests.procs import Router, spawn, stop, wait_alive
from tests.reliability.payloads import MSGPACK, big_bad, generic_bad, key_specific_bad, plan_request

pytestmark = pytest.mark.timeout(240)
NS = "rss"
PLANNER_KEYS = ("planner/plan", "planner/edit_step", "planner/update_plan", "planner/stitch", "planner/replan")


def budgeted(key: str, req: dict) -> dict:
    """``req`` with a 0.05 s planning budget when it names none: a 3D request with no terrain service waits half
    its budget for a map before its error reply, and the default second made the replan to a far goal wait 0.5 s
    of each round (28 s of the test); the reply is the same INVALID_TERRAIN_MODEL."""
    if key in ("planner/plan", "planner/replan") and "max_planning_time" not in req:
        return {**req, "max_planning_time": 0.05}
    return req


def request_mix() -> list[tuple[str, bytes, str]]:
    """One round: every generic bad payload on every planner key, the key-specific ones, a good plan, and
    one large payload (the large ones take turns)."""
    spec = key_specific_bad()
    items = [(k, b, e) for k in PLANNER_KEYS for b, e in generic_bad()]
    items += [(k, msgpack.packb(budgeted(k, v)), MSGPACK) for k in PLANNER_KEYS for v in spec.get(k, [])]
    items.append(("planner/plan", msgpack.packb(plan_request()), MSGPACK))
    return items


def test_planner_rss_plateaus_over_5000_requests():
    router = Router()
    proc = spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", NS])
    s = router.session(namespace=NS)
    try:
        wait_alive(s, f"{NS}/alive/planner")
        base = request_mix()
        big = itertools.cycle(big_bad())
        stream = itertools.cycle(base)
        marks = []
        answered = 0
        for i in range(5000):
            key, payload, enc = next(big) if i % 250 == 249 else next(stream)
            for _rep in s.get(f"{NS}/{key}", payload=payload, encoding=zenoh.Encoding(enc), timeout=10):
                answered += 1
            if i in (1000, 2000, 3000, 4000, 4999):
                marks.append(rss_mb(proc.pid))
        print("planner RSS (MB) after 1000..5000 requests:", [round(m, 1) for m in marks])
        assert answered == 5000, "every request gets an answer"
        assert max(marks) - marks[0] < 50.0, f"RSS grew after warm-up: {marks}"
        assert proc.poll() is None
    finally:
        s.close()
        stop(proc)
        router.stop()
