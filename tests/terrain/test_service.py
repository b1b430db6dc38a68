"""The terrain service over real Zenoh, in separate processes: scans in, a replica elsewhere follows, restarts heal."""
import queue
import signal
import subprocess
import tempfile
import threading
import time

import numpy as np
import pytest
import yaml
import zenoh

from common.model import codec
from common.model.errors import ServiceError
from common.runtime.client import request_once
from common.terrain.terrain_replica import TerrainReplica
from services.terrain.config import DEFAULT_CONFIG
from services.terrain.map_store import load_map
from services.terrain.sim_sensor import SimSensor
from tests.procs import spawn, stop

pytestmark = pytest.mark.timeout(120)
# a put that waits rather than drops: under load Zenoh drops a multi-megabyte put sent with the default policy
BLOCK = zenoh.CongestionControl.BLOCK


class Lines:
    """Stdout lines of a subprocess, read on a thread."""

    def __init__(self, proc):
        self.q = queue.Queue()
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc):
        for line in proc.stdout:
            self.q.put(line.strip())

    def wait(self, pred, timeout=15.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if pred(line.split()):
                return line.split()
        raise TimeoutError("no matching line")


def start_terrain(router, ns, *extra, state_dir=None):
    """The terrain service in its own process, with its own state directory (a fresh one unless given)."""
    state = str(state_dir) if state_dir is not None else tempfile.mkdtemp(prefix="terrain-state-")
    return spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", ns,
                  "--state-dir", state, *extra], stdout=subprocess.DEVNULL)


def status(session, ns):
    return request_once(session, f"{ns}/terrain/status", timeout=5.0)


def wait_status(session, ns, pred=lambda s: True, timeout=20.0):
    """The service's status once `pred` holds (retrying while the service is still starting)."""
    deadline = time.monotonic() + timeout
    st = None
    while time.monotonic() < deadline:
        try:
            st = status(session, ns)
        except ServiceError:
            st = None
        if st is not None and pred(st):
            return st
        time.sleep(0.1)
    raise TimeoutError(f"status never matched: {st}")


def publish_scans(session, ns, n, scenario="mixed", feet=(0.0, 0.0, 0.0)):
    sensor = SimSensor(scenario)
    sensor.set_feet(feet)
    pub = session.declare_publisher(f"{ns}/terrain/points", congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + 10
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    for _ in range(n):
        pub.put(codec.encode(sensor.step()))
        time.sleep(0.05)
    time.sleep(0.5)  # let the last scan leave before the publisher goes
    pub.undeclare()


def test_replica_in_another_process_follows_and_survives_a_killed_service(router, tmp_path):
    ns = "tr1"
    map_file = tmp_path / "map.fmap"
    session = router.session()
    svc = start_terrain(router, ns, state_dir=tmp_path)
    rep = spawn(["-m", "tests.terrain.replica_proc", router.endpoint, ns], stdout=subprocess.PIPE, text=True)
    lines = Lines(rep)
    try:
        wait_status(session, ns)
        publish_scans(session, ns, 3)
        st = wait_status(session, ns, lambda s: s["scans_fused"] == 3)
        assert st["known_cells"] > 20_000 and st["rejected_scans"] == 0
        v1, id1 = st["version"], st["map_id"]
        got = lines.wait(lambda w: w[1] == id1 and int(w[0]) == v1)
        assert int(got[2]) == st["known_cells"]  # the replica holds the same map

        q = request_once(session, f"{ns}/terrain/query",
                         {"positions": [[1.9, 0.0], [1.1, 0.0]], "yaw": 0.0, "fields": ["height", "support"],
                          "format": "list"})
        rise = np.tan(np.deg2rad(15))
        assert q["height"] == pytest.approx([rise, rise / 2], abs=0.01)
        assert q["support"]["support"][1] > 0.85 and q["support"]["pitch"][1] == pytest.approx(-0.2618, abs=0.05)

        saved = request_once(session, f"{ns}/terrain/save", {})  # the durable map, now
        assert saved["version"] == v1 and load_map(map_file).version == v1

        svc.send_signal(signal.SIGKILL)
        svc.wait(5)
        svc = start_terrain(router, ns, state_dir=tmp_path)
        st2 = wait_status(session, ns, lambda s: s["run_id"] != st["run_id"])
        # the same map, at once: same id, same version, same cells
        assert st2["map_id"] == id1 and st2["version"] == v1 and st2["known_cells"] == st["known_cells"]

        publish_scans(session, ns, 1, feet=(2.0, 0.0, 0.0))
        st3 = wait_status(session, ns, lambda s: s["scans_fused"] == 1)
        # 2 m ahead the rolling window moved before fusing the scan (a version of its own), then the scan's
        v2 = st3["version"]
        assert st3["moves"] == 1 and v2 == v1 + 2 and st3["origin"][0] > st2["origin"][0]
        lines.wait(lambda w: w[1] == id1 and int(w[0]) == v2)  # the replica went on, across the move
    finally:
        stop(rep)
        assert stop(svc) == 0
        session.close()
    assert load_map(map_file).version == v2  # saved atomically on shutdown
    assert not list(tmp_path.glob(".map.fmap.*"))


def test_bad_input_is_counted_and_the_service_keeps_answering(router, tmp_path):
    ns = "tr2"
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["parameter_set"]["terrain"]["max_points"] = 200_000
    cfg["parameter_set"]["terrain"]["queue_size"] = 2
    cfg_path = tmp_path / "terrain.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    session = router.session()
    svc = start_terrain(router, ns, "--config", str(cfg_path), state_dir=tmp_path / "state")
    try:
        wait_status(session, ns)
        key = f"{ns}/terrain/points"
        origin = [0.0, 0.0, 1.6]
        bad = [
            codec.encode({"points": np.zeros((10, 3), np.int32), "origin": origin}),
            codec.encode({"points": np.zeros((10, 2), np.float32), "origin": origin}),
            codec.encode({"points": np.zeros((250_000, 3), np.float32), "origin": origin}),
            codec.encode({"points": np.zeros((250_000, 3), np.float64), "origin": origin}),  # refused unread
            codec.encode({"points": {"dtype": "float32", "shape": [5, 3], "data": b"\x00" * 7}, "origin": origin}),
            codec.encode({"points": np.zeros((10, 3), np.float32)}),
            b"\xc1garbage",
        ]
        for payload in bad:
            session.put(key, payload, congestion_control=BLOCK)
            time.sleep(0.05)
        empty = {"dtype": "float32", "shape": [0, 3], "data": b""}
        harmless = [empty, np.full((50, 3), np.nan, np.float32), np.full((50, 3), 1e4, np.float32)]
        for pts in harmless:
            session.put(key, codec.encode({"points": pts, "origin": origin}), congestion_control=BLOCK)
            time.sleep(0.05)
        st = wait_status(session, ns, lambda s: s["rejected_scans"] + s["scans_fused"] == 10)
        assert st["rejected_scans"] == 7 and st["version"] == 0 and st["known_cells"] == 0
        assert st["nonfinite_points"] == 50 and st["empty_scans"] >= 2 and st["last_error"]
        q = request_once(session, f"{ns}/terrain/query", {"positions": [[1.0, 0.0]]})
        assert np.isnan(codec.unpack_array(q["height"]))[0]
        with pytest.raises(ServiceError) as e:
            request_once(session, f"{ns}/terrain/query", {"positions": [[1.0, 0.0, 2.0, 3.0]]})
        assert e.value.code.value == "INVALID_REQUEST"
        as_json = request_once(session, f"{ns}/terrain/query", {"positions": [[1.0, 0.0]], "format": "list"},
                               fmt="json")
        assert as_json["height"] == [None] and as_json["known"] == [False]  # JSON has no NaN: unknown is null
        with pytest.raises(ServiceError) as e:
            request_once(session, f"{ns}/terrain/load", {"name": "missing"})
        assert e.value.code.value == "NOT_FOUND"
        outside = tmp_path / "outside.fmap"
        for req in ({"path": str(outside)}, {"name": "../outside"}, {"name": "a/b"}, {"name": "x\x00y"},
                    {"name": "n" * 65}, {"name": ".."}, {"name": 5}):
            for verb in ("save", "load"):
                with pytest.raises(ServiceError) as e:
                    request_once(session, f"{ns}/terrain/{verb}", req)
                assert e.value.code.value == "INVALID_REQUEST", (verb, req)
        assert not outside.exists() and {p.name for p in tmp_path.iterdir()} <= {"state", "terrain.yaml"}

        # overload: a burst of scans into a queue of 2 drops the oldest and says so
        sensor = SimSensor("flat")
        msgs = [codec.encode(sensor.step()) for _ in range(12)]
        for payload in msgs:
            session.put(key, payload, congestion_control=BLOCK)
        st = wait_status(session, ns, lambda s: s["scans_received"] == 22 and s["queued_scans"] == 0
                         and s["scans_fused"] + s["dropped_scans"] + s["rejected_scans"] == 22)
        assert st["dropped_scans"] > 0 and st["version"] > 0
        saved = request_once(session, f"{ns}/terrain/save", {"name": "course_a"})
        assert (tmp_path / "state" / "maps" / "course_a.fmap").exists() and status(session, ns)["maps"] == ["course_a"]
        loaded = request_once(session, f"{ns}/terrain/load", {"name": "course_a"})
        assert loaded["version"] == saved["version"] == st["version"] and loaded["map_id"] != st["map_id"]
        assert status(session, ns)["known_cells"] == st["known_cells"]
    finally:
        assert stop(svc) == 0
        session.close()


def test_param_set_swaps_resolution_and_plugins_without_restart(router, tmp_path):
    ns = "tr3"
    rrd = tmp_path / "terrain.rrd"
    session = router.session()
    svc = start_terrain(router, ns, "--rerun", "save", str(rrd))
    replica = TerrainReplica(session, ns)
    try:
        wait_status(session, ns)
        publish_scans(session, ns, 1, scenario="flat")
        st = wait_status(session, ns, lambda s: s["scans_fused"] == 1)
        assert st["resolution"] == 0.02 and "outlier_filter" in st["plugins"]
        assert replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
        late = TerrainReplica(session, ns)  # a late joiner starts from the snapshot
        assert late.wait_for_version(st["version"], 10, map_id=st["map_id"])
        late.close()
        # an update whose base is ahead of the replica means it missed one: it resyncs from the snapshot
        resyncs = replica.stats["resyncs"]
        gap = {"map_id": st["map_id"], "version": st["version"] + 5, "base_version": st["version"] + 4,
               "resolution": 0.02, "origin": [-4.0, -6.0], "shape": [600, 800], "tile_size": 64, "tiles": []}
        session.put(f"{ns}/terrain/update", codec.encode(gap))
        deadline = time.monotonic() + 10
        while replica.stats["resyncs"] == resyncs and time.monotonic() < deadline:
            time.sleep(0.05)
        assert replica.stats["gaps"] >= 1 and replica.stats["resyncs"] > resyncs
        assert replica.version == st["version"]
        msg = {"role": "terrain", "parameter_set": {"name": "coarse", "revision": 3, "params": {
            "plugin_set": "terrain_no_outlier",
            "terrain": {"resolution": 0.05, "roi": {"radius": 2.5, "lateral": 1.5, "forward_offset": 0.0}}}}}
        session.put(f"{ns}/params/active/terrain", codec.encode(msg))
        st2 = wait_status(session, ns, lambda s: s["resolution"] == 0.05)
        assert st2["parameter_set"] == "coarse" and st2["revision"] == 3 and "outlier_filter" not in st2["plugins"]
        publish_scans(session, ns, 1, scenario="flat")
        st3 = wait_status(session, ns, lambda s: s["scans_fused"] == 2)
        assert replica.wait_for_version(st3["version"], 10, map_id=st3["map_id"])
        m = replica.snapshot()
        assert m.resolution == 0.05 and np.isnan(m.heights_at([[3.0, 0.0]])[0])  # the new 2.5 m ROI
        assert m.heights_at([[1.5, 0.0]])[0] == pytest.approx(0.0, abs=0.01)
    finally:
        replica.close()
        assert stop(svc) == 0
        session.close()
    from rerun.chunk import RrdReader
    entities = {c.entity_path for c in RrdReader(str(rrd)).stream().to_chunks()}
    assert any(e.startswith("/world/terrain/tiles/") for e in entities)
    assert {"/metrics/terrain/update_latency_ms", "/metrics/terrain/points_in",
            "/metrics/terrain/points_kept"} <= entities


def test_sim_sensor_follows_the_robot_feet(router):
    ns = "tr4"
    session = router.session()
    got = queue.Queue()
    sub = session.declare_subscriber(f"{ns}/terrain/points", lambda s: got.put(s.payload.to_bytes()))
    proc = spawn(["-m", "services.terrain.sim_sensor", "--connect", router.endpoint, "--namespace", ns,
                  "--scenario", "flat", "--rate", "10", "--sensors", "depth"], stdout=subprocess.DEVNULL)
    try:
        msg, _ = codec.decode(got.get(timeout=20))
        from common.model.schemas import validate
        validate("terrain_points", msg)
        assert msg["origin"] == pytest.approx([0.0, 0.0, 1.6])
        pts = codec.unpack_array(msg["points"], dtype="float32", ndim=2)
        assert pts.shape[0] > 10_000
        feet = {"left": {"leg": "left", "pose": {"position": [1.5, 0.11, 0.0], "orientation": [0, 0, 0, 1]}},
                "right": {"leg": "right", "pose": {"position": [1.5, -0.11, 0.0], "orientation": [0, 0, 0, 1]}}}
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            session.put(f"{ns}/robot/feet", codec.encode(feet))
            msg, _ = codec.decode(got.get(timeout=5))
            if msg["origin"][0] == pytest.approx(1.5):
                break
        assert msg["origin"] == pytest.approx([1.5, 0.0, 1.6])
        svc = start_terrain(router, ns)  # sensor and service, each its own process, meet through the router
        try:
            st = wait_status(session, ns, lambda s: s["scans_fused"] >= 2)
            assert st["known_cells"] > 10_000 and st["rejected_scans"] == 0
        finally:
            assert stop(svc) == 0
    finally:
        stop(proc)
        sub.undeclare()
        session.close()
