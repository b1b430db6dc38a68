"""A plan check that asks for a map version the planner's replica has not taken yet waits for it (woken by the
replica, not polled for), and one asking for a version that never comes is answered on the newest map within the
wait's bound: an in-process planner service whose replica follows a real terrain service."""
import argparse
import threading
import time

import pytest

from services.planner import service as planner_service
from services.planner.service import PlannerService
from tests.procs import stop
from tests.reliability.payloads import small_plan
from tests.terrain.test_service import publish_scans, start_terrain, wait_status

pytestmark = pytest.mark.timeout(180)


def check(planner: PlannerService, **extra) -> dict:
    return planner.svc.call("planner/update_plan", {"plan": small_plan(), "modes": ["validity"], **extra})


def test_a_check_for_a_newer_map_version_is_made_on_it_and_one_that_never_comes_is_not_kept_waiting(router,
                                                                                                   monkeypatch):
    ns = "vwait"
    session = router.session()
    terrain = start_terrain(router, ns)
    planner = PlannerService(argparse.Namespace(connect=[router.endpoint], listen=[], namespace=ns,
                                                zenoh_config=None, rerun=["off"], mode="client", params="default",
                                                queue_size=4, feedback_rate=10.0))
    try:
        wait_status(session, ns)
        publish_scans(session, ns, 1)
        st = wait_status(session, ns, lambda s: s["scans_fused"] >= 1)
        assert planner.replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
        assert check(planner)["terrain_version"] == st["version"]  # no version asked for: the map there is

        monkeypatch.setattr(planner_service, "VERSION_WAIT", 30.0)
        replies: list[dict] = []
        asking = threading.Thread(target=lambda: replies.append(check(planner, terrain_version=st["version"] + 1)))
        asking.start()
        asking.join(1.0)
        assert asking.is_alive() and not replies, "the check did not wait for the version it asked for"
        t0 = time.monotonic()
        publish_scans(session, ns, 1, feet=(0.5, 0.0, 0.0))
        asking.join(20.0)
        assert replies and replies[0]["terrain_version"] >= st["version"] + 1
        assert time.monotonic() - t0 < 10.0  # woken by the new version, not by the end of the wait

        monkeypatch.setattr(planner_service, "VERSION_WAIT", 0.3)
        have = planner.replica.version
        t0 = time.monotonic()
        reply = check(planner, terrain_version=have + 1000)
        assert 0.3 <= time.monotonic() - t0 < 3.0
        assert reply["terrain_version"] == planner.replica.version >= have
    finally:
        planner.svc.close()
        planner.replica.close()
        assert stop(terrain) == 0
        session.close()
