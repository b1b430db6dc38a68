"""The map restore policy (the issue's R10): a restart within ``terrain/resume_window`` continues the map; a cold
start after it begins empty and keeps the old map as ``maps/previous``; ``terrain/load`` and ``--resume-map``
bring it back on purpose; ``terrain/clear`` empties the map with a new id and a replica follows."""
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from common.model.errors import ErrorCode, ServiceError
from common.runtime.client import request_once
from common.terrain.terrain_replica import TerrainReplica
from tests.procs import ROOT, stop
from tests.terrain.test_service import publish_scans, start_terrain, wait_status

pytestmark = pytest.mark.timeout(180)
TWO_HOURS = 7200.0


def age_saved_map(path, seconds):
    """Make the durable map look saved ``seconds`` ago (a robot switched off that long)."""
    t = time.time() - seconds
    os.utime(path, (t, t))


def test_restore_policy_resume_cold_start_snapshot_load_and_clear(router, tmp_path):
    ns = "restore"
    state = tmp_path / "state"
    durable = state / "map.fmap"
    session = router.session()
    replica = TerrainReplica(session, ns)
    proc = start_terrain(router, ns, state_dir=state)
    try:
        wait_status(session, ns, timeout=60)
        publish_scans(session, ns, 3)
        built = wait_status(session, ns, lambda s: s["scans_fused"] == 3 and s["saved_version"] == s["version"])
        assert built["restored"] is None and built["snapshot"] is None and built["known_cells"] > 20_000

        # a supervisor's restart, seconds after the last save: the map goes on, and status says where it came from
        stop(proc)
        proc = start_terrain(router, ns, state_dir=state)
        st = wait_status(session, ns, lambda s: s["run_id"] != built["run_id"], timeout=60)
        assert (st["map_id"], st["version"], st["known_cells"]) == \
            (built["map_id"], built["version"], built["known_cells"])
        r = st["restored"]
        assert r["from"] == str(durable) and r["cells"] == built["known_cells"] and 0 <= r["age_s"] < 60
        assert st["snapshot"] is None

        # a cold start two hours later: empty, the old map kept as maps/previous, and said so
        stop(proc)
        age_saved_map(durable, TWO_HOURS)
        proc = start_terrain(router, ns, state_dir=state)
        cold = wait_status(session, ns, lambda s: s["run_id"] != st["run_id"], timeout=60)
        assert cold["known_cells"] == 0 and cold["restored"] is None and cold["map_id"] != built["map_id"]
        snap = cold["snapshot"]
        assert snap["name"] == "previous" and snap["cells"] == built["known_cells"] and snap["age_s"] >= TWO_HOURS
        assert snap["map_id"] == built["map_id"] and "previous" in cold["maps"]
        out = subprocess.run([sys.executable, "-m", "common.apps.cli", "status", "--connect", router.endpoint,
                              "--namespace", ns, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=60,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        shown = json.loads(out.stdout.strip().splitlines()[-1])["terrain"]
        assert shown["restored"] is None and shown["snapshot"]["cells"] == built["known_cells"], out.stdout

        # brought back on purpose: a new map id (replicas resync), and status says where from
        assert replica.wait_for_version(0, 10, map_id=cold["map_id"])
        back = request_once(session, f"{ns}/terrain/load", {"name": "previous"}, timeout=10.0)
        st = wait_status(session, ns, lambda s: s["map_id"] == back["map_id"])
        assert st["known_cells"] == built["known_cells"] and st["restored"]["from"] == "maps/previous"
        assert replica.wait_for_version(back["version"], 10, map_id=back["map_id"])

        # terrain/clear: empty, a new id, the replica follows to the empty map
        cleared = request_once(session, f"{ns}/terrain/clear", {}, timeout=10.0)
        assert cleared["cleared_cells"] == built["known_cells"] and cleared["map_id"] != back["map_id"]
        st = wait_status(session, ns, lambda s: s["map_id"] == cleared["map_id"])
        assert st["known_cells"] == 0 and st["restored"] is None
        assert replica.wait_for_version(cleared["version"], 10, map_id=cleared["map_id"])
        assert not np.isfinite(replica.snapshot().height).any()
        with pytest.raises(ServiceError) as bad:
            request_once(session, f"{ns}/terrain/clear", {"path": "/etc"}, timeout=5.0)
        assert bad.value.code == ErrorCode.INVALID_REQUEST

        # a map lent without a copy (what the planner plans on) does not change under its reader
        lent = replica.shared_snapshot()
        publish_scans(session, ns, 1)
        fused = wait_status(session, ns, lambda s: s["scans_fused"] >= 1 and s["saved_version"] == s["version"]
                            and s["known_cells"] > 0)
        assert replica.wait_for_version(fused["version"], 10, map_id=fused["map_id"])
        assert lent.version == cleared["version"] and not np.isfinite(lent.height).any()
        assert np.isfinite(replica.snapshot().height).sum() == fused["known_cells"]

        # --resume-map continues a map however old it is
        stop(proc)
        age_saved_map(durable, TWO_HOURS)
        proc = start_terrain(router, ns, "--resume-map", state_dir=state)
        st = wait_status(session, ns, lambda s: s["run_id"] != fused["run_id"], timeout=60)
        assert st["map_id"] == fused["map_id"] and st["known_cells"] == fused["known_cells"]
        assert st["restored"]["why"] == "--resume-map" and st["restored"]["age_s"] >= TWO_HOURS
    finally:
        replica.close()
        stop(proc)
        session.close()
