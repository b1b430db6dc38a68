"""A leased replica map stays as it was for its reader while updates arrive, and is updated in place (no copy of
the whole map) once no reader holds it: through the real terrain service."""
import numpy as np
import pytest

from common.terrain.terrain_replica import TerrainReplica
from tests.procs import stop
from tests.terrain.test_service import publish_scans, start_terrain, wait_status

pytestmark = pytest.mark.timeout(120)


def _scan(session, ns, replica, fused, feet):
    publish_scans(session, ns, 1, feet=feet)
    st = wait_status(session, ns, lambda s: s["scans_fused"] >= fused)
    assert replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
    return st


def test_a_leased_map_never_changes_under_its_reader_and_a_free_one_is_updated_in_place(router):
    ns = "lease1"
    session = router.session()
    svc = start_terrain(router, ns)
    replica = TerrainReplica(session, ns)
    try:
        wait_status(session, ns)
        first = _scan(session, ns, replica, 1, (0.0, 0.0, 0.0))
        with replica.lease() as held:
            seen = held.height.copy()
            second = _scan(session, ns, replica, 2, (0.8, 0.3, 0.0))
            assert second["version"] > first["version"]
            assert held.version == first["version"] and np.array_equal(held.height, seen, equal_nan=True)
            live = replica.map
            assert live is not held and live.version == second["version"]
            assert not np.array_equal(live.height, seen, equal_nan=True)
        third = _scan(session, ns, replica, 3, (1.6, -0.3, 0.0))
        assert replica.map is live and live.version == third["version"]  # nobody held it: no copy was made
        with replica.lease() as again:
            assert again is live
        assert held.version == first["version"] and np.array_equal(held.height, seen, equal_nan=True)
    finally:
        replica.close()
        assert stop(svc) == 0
        session.close()
