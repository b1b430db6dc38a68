"""The terrain map survives a kill -9 under ``footstep up``: the restarted service serves it at once."""
import os
import queue
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from common.runtime.zenoh_session import open_session, session_options
from common.terrain.terrain_replica import TerrainReplica
from tests.procs import free_port, spawn, stop
from tests.terrain.test_service import publish_scans, wait_status

pytestmark = pytest.mark.timeout(180)


def test_kill_9_under_footstep_up_keeps_the_map(tmp_path):
    ns = "durable"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    up = spawn(["-m", "common.apps.launcher", "--listen", endpoint, "--namespace", ns,
                "--state-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in up.stdout], daemon=True).start()
    session = None
    replica = None
    try:
        pids = None
        deadline = time.monotonic() + 90
        while pids is None and time.monotonic() < deadline:
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            if " pid " in line:
                pids = dict(part.strip().split(" pid ") for part in line.split(":", 1)[1].split(","))
        terrain_pid = int(pids["terrain"])
        session = open_session(session_options(connect=endpoint, mode="client", namespace=ns))
        replica = TerrainReplica(session, ns)
        wait_status(session, ns, timeout=60)
        publish_scans(session, ns, 3)
        before = wait_status(session, ns, lambda s: s["scans_fused"] == 3 and s["saved_version"] == s["version"])
        assert before["known_cells"] > 20_000
        assert replica.wait_for_version(before["version"], 10, map_id=before["map_id"])
        resyncs = replica.stats["resyncs"]

        os.kill(terrain_pid, signal.SIGKILL)
        after = wait_status(session, ns, lambda s: s["run_id"] != before["run_id"], timeout=60)
        # the first answer of the restarted service already holds the map: no scan has arrived since
        assert after["scans_received"] == 0
        assert (after["map_id"], after["version"], after["known_cells"]) == \
            (before["map_id"], before["version"], before["known_cells"])
        assert os.path.exists(tmp_path / ns / "terrain" / "map.fmap")  # STATE/{namespace}/{service}

        publish_scans(session, ns, 1, feet=(1.0, 0.0, 0.0))
        st = wait_status(session, ns, lambda s: s["scans_fused"] == 1)
        assert st["version"] == before["version"] + 1 + st["moves"]  # 1 m ahead the window may move first
        assert replica.wait_for_version(st["version"], 10, map_id=before["map_id"])
        assert replica.stats["resyncs"] == resyncs  # it went on from its version: no gap, no snapshot
        m = replica.snapshot()
        assert np.isfinite(m.height).sum() >= before["known_cells"]
    finally:
        if replica is not None:
            replica.close()
        if session is not None:
            session.close()
        stop(up, timeout=30)


def test_a_replica_ahead_of_a_crashed_service_takes_its_snapshot(router, tmp_path):
    """Updates fused after the last save die with the process; a replica that has them must not keep them."""
    import yaml

    from services.terrain.config import DEFAULT_CONFIG
    from tests.terrain.test_service import start_terrain

    ns = "crash"
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["parameter_set"]["terrain"]["save_period"] = 600.0
    cfg_path = tmp_path / "terrain.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    session = router.session()
    replica = TerrainReplica(session, ns)
    svc = start_terrain(router, ns, "--config", str(cfg_path), state_dir=tmp_path / "state")
    try:
        wait_status(session, ns)
        publish_scans(session, ns, 1)
        saved = wait_status(session, ns, lambda s: s["scans_fused"] == 1)
        from common.runtime.client import request_once
        request_once(session, f"{ns}/terrain/save", {})
        publish_scans(session, ns, 2, feet=(2.0, 0.0, 0.0))  # fused, published, never saved
        lost = wait_status(session, ns, lambda s: s["scans_fused"] == 3)
        assert replica.wait_for_version(lost["version"], 10)
        svc.send_signal(signal.SIGKILL)
        svc.wait(5)
        svc = start_terrain(router, ns, "--config", str(cfg_path), state_dir=tmp_path / "state")
        back = wait_status(session, ns, lambda s: s["run_id"] != lost["run_id"])
        assert back["version"] == saved["version"] < lost["version"] and back["map_id"] == saved["map_id"]
        deadline = time.monotonic() + 15
        while replica.version != back["version"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert replica.version == back["version"] and replica.stats["gaps"] >= 1
        assert np.isfinite(replica.snapshot().height).sum() == back["known_cells"]
    finally:
        replica.close()
        stop(svc)
        session.close()
