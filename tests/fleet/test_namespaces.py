"""Two robots started from one working directory share nothing: not the map, not saved maps, not parameter sets
(the issue's R8 and R9), and files of the layout before namespaces are never read into another namespace."""
import time

import numpy as np
import pytest

from common.model.errors import ServiceError
from common.runtime.client import request_once
from services.terrain.map_store import load_map
from tests.fleet.plain import start_plain
from tests.procs import stop, wait_alive
from tests.terrain.test_service import publish_scans, wait_status

pytestmark = pytest.mark.timeout(180)

RAMP_TOP = [[1.9, 0.0]]  # the mixed world's ramp top: 0.27 m up


def height_at(session, ns, pos):
    return request_once(session, f"{ns}/terrain/query", {"positions": pos, "fields": ["height", "known"],
                                                         "format": "list"}, timeout=5.0)


def set_names(session, ns):
    names = []
    for r in session.get(f"{ns}/params/sets/*", timeout=5.0):
        if r.ok is not None:
            names.append(str(r.ok.key_expr).rsplit("/", 1)[-1])
    return names


def test_two_namespaces_from_one_directory_share_nothing(router, tmp_path):
    procs = {}
    session = router.session()
    try:
        for ns in ("robot1", "robot2"):
            procs[(ns, "terrain")] = start_plain(tmp_path, router.endpoint, "terrain", ns)
            procs[(ns, "params")] = start_plain(tmp_path, router.endpoint, "params", ns)
        for ns in ("robot1", "robot2"):
            wait_alive(session, f"{ns}/alive/terrain", 60)
            wait_alive(session, f"{ns}/alive/params", 60)

        publish_scans(session, "robot1", 3)
        st1 = wait_status(session, "robot1", lambda s: s["scans_fused"] == 3 and s["saved_version"] == s["version"])
        assert height_at(session, "robot1", RAMP_TOP)["height"][0] == pytest.approx(0.268, abs=0.02)
        request_once(session, "robot1/terrain/save", {"name": "yard"})
        request_once(session, "robot1/params/update",
                     {"name": "robot1_only", "params": {"plugin_set": "default", "step": {"swing_height": 0.12}}},
                     timeout=5.0)

        # R8: robot2 never got a scan, so it knows nothing there; R9: robot1's set is robot1's
        st2 = request_once(session, "robot2/terrain/status", timeout=5.0)
        assert st2["known_cells"] == 0 and st2["maps"] == [] and st2["restored"] is None
        assert height_at(session, "robot2", RAMP_TOP)["known"] == [False]
        assert "robot1_only" in set_names(session, "robot1")
        assert "robot1_only" not in set_names(session, "robot2")
        with pytest.raises(ServiceError):
            request_once(session, "robot2/params/sets/robot1_only", timeout=5.0)

        # the files are where the docs say, one tree per namespace
        assert load_map(tmp_path / "var" / "robot1" / "terrain" / "map.fmap").map_id == st1["map_id"]
        assert (tmp_path / "var" / "robot1" / "terrain" / "maps" / "yard.fmap").exists()
        assert (tmp_path / "var" / "robot1" / "params" / "sets" / "robot1_only.json").exists()
        assert not (tmp_path / "var" / "terrain").exists() and not (tmp_path / "var" / "params").exists()

        # a restarted robot2 still starts from its own (empty) world, not robot1's file
        stop(procs.pop(("robot2", "terrain")))
        procs[("robot2", "terrain")] = start_plain(tmp_path, router.endpoint, "terrain", "robot2")
        again = wait_status(session, "robot2", lambda s: s["run_id"] != st2["run_id"], timeout=60)
        assert again["known_cells"] == 0 and again["map_id"] != st1["map_id"]
    finally:
        for p in procs.values():
            stop(p)
        session.close()


def test_files_of_the_layout_before_namespaces_are_not_read_into_another_namespace(router, tmp_path):
    """``./var/terrain/map.fmap`` of an older version: robot2 leaves it and says so in one line; the default
    namespace takes it over (moved to ``./var/footstep/terrain``)."""
    from common.terrain.terrain_map import ElevationMap
    from services.terrain.map_store import save_map
    old = ElevationMap.empty(0.02, (-1.0, 1.0), (-1.0, 1.0), 64)
    old.height[10:20, 10:20] = 0.3
    save_map(old, tmp_path / "var" / "terrain" / "map.fmap")
    session = router.session()
    procs = []
    try:
        procs.append(start_plain(tmp_path, router.endpoint, "terrain", "robot2"))
        wait_alive(session, "robot2/alive/terrain", 60)
        st = request_once(session, "robot2/terrain/status", timeout=5.0)
        assert st["known_cells"] == 0 and st["map_id"] != old.map_id
        assert (tmp_path / "var" / "terrain" / "map.fmap").exists()
        deadline = time.monotonic() + 5
        log = ""
        while "not reading map.fmap" not in log and time.monotonic() < deadline:
            log = (tmp_path / "robot2-terrain.log").read_text()
            time.sleep(0.1)
        lines = [line for line in log.splitlines() if "not reading map.fmap" in line]
        assert len(lines) == 1 and "var/robot2/terrain" in lines[0], log

        procs.append(start_plain(tmp_path, router.endpoint, "terrain", "footstep"))
        wait_alive(session, "footstep/alive/terrain", 60)
        st = request_once(session, "footstep/terrain/status", timeout=5.0)
        assert st["map_id"] == old.map_id and st["known_cells"] == int(np.count_nonzero(np.isfinite(old.height)))
        assert st["restored"]["from"].endswith("var/footstep/terrain/map.fmap")
        assert not (tmp_path / "var" / "terrain" / "map.fmap").exists()
    finally:
        for p in procs:
            stop(p)
        session.close()
