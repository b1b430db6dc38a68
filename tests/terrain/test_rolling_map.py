"""The rolling map through the real terrain service: the window follows the sensor in whole tiles, keeps the heights
it holds across its moves (the replica agrees with the snapshot), stays the same size however far the robot goes,
and a restart continues a moved map at its origin; the fixed world window is still there by configuration."""
import time

import numpy as np
import pytest
import yaml
import zenoh

from benchmarks.stats import rss_mb
from common.model import codec
from common.runtime.client import request_once
from common.terrain.terrain_map import ElevationMap
from common.terrain.terrain_replica import TerrainReplica
from services.terrain.config import DEFAULT_CONFIG
from tests.procs import stop
from tests.terrain.test_service import start_terrain, wait_status

pytestmark = pytest.mark.timeout(240)
SENSOR_Z = 1.2
TILE = 64 * 0.02


def ground(x, y):
    """A surface with a distinct height everywhere (a shifted or mixed-up cell shows)."""
    return 0.05 + 0.04 * np.sin(3.0 * x) * np.cos(2.0 * y) + 0.01 * x


def patch(x0, x1, y0, y1, spacing=0.02):
    """Points of the ground over a rectangle, on a grid offset from the cells' edges."""
    xs = np.arange(x0 + 0.5 * spacing, x1, spacing)
    ys = np.arange(y0 + 0.5 * spacing, y1, spacing)
    xx, yy = np.meshgrid(xs, ys)
    return np.column_stack([xx.ravel(), yy.ravel(), ground(xx.ravel(), yy.ravel())])


class Rig:
    """A terrain service on the router with a client session, the planner's replica of its map (``replica``)
    and, once the test sets it, a scan publisher; ``close`` takes them down, the publisher first."""

    def __init__(self, router, ns, *flags, state_dir, replica=True):
        self.session = router.session()
        self.replica = TerrainReplica(self.session, ns, remember=True) if replica else None
        self.proc = start_terrain(router, ns, *flags, state_dir=state_dir)
        self.scans: Scans | None = None

    def close(self) -> None:
        if self.scans is not None:
            self.scans.close()
        if self.replica is not None:
            self.replica.close()
        stop(self.proc)
        self.session.close()


class Scans:
    """Publishes point clouds on terrain/points and waits until the service has fused each one."""

    def __init__(self, session, ns):
        self.session, self.ns = session, ns
        self.pub = session.declare_publisher(f"{ns}/terrain/points", congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        while not self.pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        self.sent = wait_status(session, ns, timeout=60)["scans_received"]

    def send(self, points, sensor, wait=True):
        msg = {"points": codec.pack_array(np.asarray(points, np.float64)), "origin": [sensor[0], sensor[1], SENSOR_Z],
               "stamp": time.time()}
        self.pub.put(codec.encode(msg))
        self.sent += 1
        if wait:
            return wait_status(self.session, self.ns, lambda s: s["scans_fused"] + s["rejected_scans"]
                               + s["dropped_scans"] >= self.sent)
        return None

    def close(self):
        self.pub.undeclare()


def query(session, ns, xy, fields=("height", "known")):
    return request_once(session, f"{ns}/terrain/query", {"positions": np.asarray(xy, float).tolist(),
                                                         "fields": list(fields), "format": "list"})


def snapshot(session, ns) -> ElevationMap:
    return ElevationMap.from_update(request_once(session, f"{ns}/terrain/map", {}, timeout=10.0))


def area_a():
    """Query points over the first area the robot sees, x 3 .. 4.4, y -0.9 .. 0.9 (cell centres)."""
    xx, yy = np.meshgrid(np.arange(3.01, 4.4, 0.1), np.arange(-0.89, 0.9, 0.1))
    return np.column_stack([xx.ravel(), yy.ravel()])


def test_the_window_follows_the_sensor_and_keeps_its_heights_across_moves(router, tmp_path):
    ns = "roll1"
    state = tmp_path / "state"
    rig = Rig(router, ns, state_dir=state)
    session, replica = rig.session, rig.replica
    try:
        scans = rig.scans = Scans(session, ns)
        st0 = wait_status(session, ns)
        assert st0["mode"] == "rolling" and st0["shape"] == [600, 600]  # 12 x 12 m at 2 cm
        # the window starts centred on the world origin, on the world's tile grid
        assert np.allclose(np.asarray(st0["origin"]) / TILE, np.round(np.asarray(st0["origin"]) / TILE))
        # scan at the start: area A ahead, and a strip behind the robot that the walk will leave behind
        first = np.vstack([patch(2.9, 4.5, -1.0, 1.0), patch(-2.0, -1.0, -1.0, 1.0)])
        st1 = scans.send(first, (0.0, 0.0))
        assert st1["scans_fused"] == 1 and st1["moves"] == 0
        a = area_a()
        before = query(session, ns, a)
        assert all(before["known"]) and np.allclose(before["height"], ground(a[:, 0], a[:, 1]), atol=0.003)
        assert query(session, ns, [[-1.5, 0.0]])["known"] == [True]

        # the robot walks 8.5 m along x; each scan sees only a strip beside it (never area A again)
        origins = [tuple(st1["origin"])]
        for px in np.arange(0.5, 8.51, 0.5):
            st = scans.send(patch(px - 1.0, px + 1.0, 2.0, 3.5), (px, 0.0))
            origins.append(tuple(st["origin"]))
        assert st["rejected_scans"] == 0 and st["dropped_scans"] == 0
        # it moved in whole tiles, keeping the sensor near its centre; its size never changed
        assert st["moves"] >= 5 and st["shape"] == [600, 600]
        steps = np.diff(np.asarray(origins), axis=0) / TILE
        assert np.allclose(steps, np.round(steps)) and np.all(steps[:, 1] == 0)
        centre = np.asarray(st["origin"]) + 6.0  # within terrain/map/recenter (1 m) of the sensor
        assert abs(centre[0] - 8.5) <= 1.0 + 1e-9 and abs(centre[1]) <= 0.5 * TILE + 1e-9

        # area A is still in the window, with the very heights it had; what was behind the start is gone
        after = query(session, ns, a)
        assert after["known"] == before["known"]
        assert np.allclose(after["height"], before["height"], rtol=0, atol=1e-9)
        assert query(session, ns, [[-1.5, 0.0]])["known"] == [False]

        # the planner's replica followed every move by shifting, and agrees with the snapshot cell for cell
        assert replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
        snap = snapshot(session, ns)
        with replica.lock:
            rep = replica.map.copy()
        assert rep.origin == snap.origin == tuple(st["origin"]) and rep.version == snap.version
        assert rep.rolling and snap.rolling  # the planner knows ground off this map may still come into it
        assert np.array_equal(np.isfinite(rep.height), np.isfinite(snap.height))
        assert np.allclose(rep.height, snap.height, atol=1e-6, equal_nan=True)
        assert np.allclose(rep.heights_at(a), before["height"], atol=0.0006)  # quantised to 1 mm
        # only its first snapshot, and one more per update missed on a loaded machine (a gap), never for a move
        assert replica.stats["resyncs"] <= 1 + replica.stats["gaps"] and replica.stats["gaps"] <= 2, replica.stats
        # it remembers, coarsely, the strip behind the start that the window dropped: what the body path reads there
        share, low, top, _ = rep.memory.blocks_at(np.array([-1.55]), np.array([0.05]), rep.resolution)
        truth = ground(np.arange(-1.59, -1.5, 0.02)[:, None], np.arange(0.01, 0.1, 0.02)[None, :])
        assert share[0] == 1.0 and low[0] <= truth.min() + 0.001 and top[0] >= truth.max() - 0.001
        assert top[0] - low[0] < 0.02

        # a restart continues the moved map at its origin, with its heights
        stop(rig.proc)
        rig.proc = start_terrain(router, ns, state_dir=state)
        st2 = wait_status(session, ns, lambda s: s["run_id"] != st["run_id"], timeout=60)
        assert (st2["map_id"], st2["version"], st2["origin"]) == (st["map_id"], st["version"], st["origin"])
        assert st2["restored"]["origin"] == st["origin"]  # provenance: where the restored window was
        assert np.allclose(query(session, ns, a)["height"], before["height"], rtol=0, atol=1e-9)
        scans.sent = 0
        st3 = scans.send(patch(8.0, 9.0, 2.0, 3.0), (8.5, 0.0))
        assert st3["moves"] == 0 and st3["origin"] == st["origin"]  # the restored window still fits the robot
        assert replica.wait_for_version(st3["version"], 10, map_id=st["map_id"])
    finally:
        rig.close()


def test_memory_stays_bounded_over_a_40_m_drive(router, tmp_path):
    ns = "roll2"
    rig = Rig(router, ns, state_dir=tmp_path / "state")
    session, replica, proc = rig.session, rig.replica, rig.proc
    try:
        scans = rig.scans = Scans(session, ns)
        rss, shapes = [], set()
        for i, px in enumerate(np.arange(0.0, 40.01, 0.25)):
            pts = patch(px - 2.0, px + 3.5, -2.5, 2.5, spacing=0.04)
            st = scans.send(pts, (px, 0.0), wait=i % 8 == 0)
            if st is not None:
                shapes.add(tuple(st["shape"]))
                rss.append(rss_mb(proc.pid))
        st = scans.send(patch(40.0, 42.0, -1.0, 1.0), (40.0, 0.0))
        rss.append(rss_mb(proc.pid))
        assert shapes == {(600, 600)} and tuple(st["shape"]) == (600, 600)
        # the window holds at most the last 12 m of the 5 m wide swath, not all 44 m of it
        assert st["moves"] >= 10 and st["known_cells"] <= 12 * 5 / 0.02 ** 2
        assert abs(st["origin"][0] + 6.0 - 40.0) <= 1.0 + 1e-9
        # from the first few metres (kernels compiled, buffers grown) to the last: no growth with distance
        assert max(rss[3:]) - rss[3] < 40.0, rss
        assert replica.wait_for_version(st["version"], 10, map_id=st["map_id"])
        with replica.lock:
            rep = replica.map.copy()
        snap = snapshot(session, ns)
        assert rep.shape == (600, 600) and rep.origin == snap.origin == tuple(st["origin"])
        assert rep.memory.shape == (480, 480)  # the coarse memory of the dropped ground is bounded too
        assert abs(rep.memory.origin[0] + 24.0 - 40.0) <= 12.0 + 0.1
        assert np.allclose(rep.height, snap.height, atol=1e-6, equal_nan=True)
    finally:
        rig.close()


def test_fixed_mode_keeps_the_world_window(router, tmp_path):
    ns = "roll3"
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["parameter_set"]["terrain"]["map"]["mode"] = "fixed"
    cfg_path = tmp_path / "terrain.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    rig = Rig(router, ns, "--config", str(cfg_path), state_dir=tmp_path / "state", replica=False)
    session = rig.session
    try:
        scans = rig.scans = Scans(session, ns)
        st = wait_status(session, ns)
        assert st["mode"] == "fixed" and st["origin"] == [-4.0, -6.0] and st["shape"] == [600, 800]
        scans.send(patch(2.9, 4.5, -1.0, 1.0), (0.0, 0.0))
        st = scans.send(patch(10.0, 14.0, -1.0, 1.0), (11.0, 0.0))  # past the window's end at x = 12
        assert st["moves"] == 0 and st["origin"] == [-4.0, -6.0] and st["outside_points"] > 0
        assert query(session, ns, [[3.5, 0.0], [11.5, 0.0], [12.5, 0.0]])["known"] == [True, True, False]
        assert not snapshot(session, ns).rolling
    finally:
        rig.close()
