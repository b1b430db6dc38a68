"""Moving the map's window (grid_map's move()): data fixed in the world, cells that leave dropped, new cells
unknown; updates replay moves on a replica; the fusion state moves along; when the rolling window moves."""
import numpy as np
import pytest

from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages
from services.terrain.rolling import RollingWindow

TILE = 16 * 0.02


def random_map(seed=0) -> ElevationMap:
    m = ElevationMap.empty(0.02, (0.0, 6 * TILE), (0.0, 4 * TILE), tile_size=16)
    rng = np.random.default_rng(seed)
    m.height[:] = rng.random(m.shape)
    m.normal[:] = [0.0, 0.0, 1.0]
    m.variance[:] = 1e-4
    m.stamp[:] = 100.0
    m.mark_changed((0, m.shape[0]), (0, m.shape[1]))
    return m


def test_a_move_keeps_the_world_drops_what_leaves_and_leaves_new_cells_unknown():
    m = random_map()
    xs, ys = np.meshgrid(np.arange(0.01, 6 * TILE, 0.02), np.arange(0.01, 4 * TILE, 0.02))
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    def cells_at(m):
        r, c, inside = m.cell_index(xy[:, 0], xy[:, 1])
        return np.where(inside, m.height[np.clip(r, 0, m.shape[0] - 1), np.clip(c, 0, m.shape[1] - 1)], np.nan)

    before = cells_at(m)
    v = m.version
    assert m.move((2 * TILE, -TILE), stamp=7.0)
    assert m.version == v + 1 and m.origin == (2 * TILE, -TILE) and m.shape == (64, 96)
    after = cells_at(m)
    stays = (xy[:, 0] >= 2 * TILE) & (xy[:, 1] < 3 * TILE)
    assert np.array_equal(after[stays], before[stays])  # bitwise: the same cells, found at their new index
    assert np.isnan(after[~stays]).all()  # dropped, not left behind at a wrong place
    assert np.allclose(m.heights_at(xy)[stays], before[stays], atol=1e-6)  # the batch lookups agree
    new = ~np.isfinite(m.height)
    assert new.sum() == 64 * 96 - 48 * 64  # the cells the window newly covers: unknown, stamped, of the move
    assert (m.cell_version[new] == m.version).all() and (m.stamp[new] == 7.0).all()
    assert (m.tile_versions[0, :] == m.version).all() and (m.tile_versions[:, 4:] == m.version).all()
    assert (m.tile_versions[1:, :4] == v).all()
    assert not m.move(m.origin)  # already there
    with pytest.raises(ValueError, match="whole number"):
        m.move((2 * TILE + 0.02, -TILE))  # less than a tile would cut the tiles
    far = m.copy()
    far.move((100 * TILE, 0.0))  # farther than the window: all unknown
    assert not np.isfinite(far.height).any() and (far.cell_version == far.version).all()


def test_an_update_since_any_older_version_replays_the_moves_on_a_replica():
    """Out by two tiles and back by one: cells that left and came back are unknown on the map, and an update
    since a version before both moves makes a replica say so too (it never keeps their old heights)."""
    m = random_map(1)
    replica = m.copy()
    v0 = m.version
    m.move((2 * TILE, 0.0))
    m.height[10:20, 10:20] = 5.0
    m.mark_changed((10, 20), (10, 20))
    m.move((TILE, TILE))
    update = m.tile_update(v0)
    assert update["origin"] == [TILE, TILE] and update["base_version"] == v0
    replica.apply_tiles(update)
    assert replica.origin == m.origin and replica.version == m.version
    assert np.array_equal(np.isfinite(replica.height), np.isfinite(m.height))
    assert np.allclose(replica.height, m.height, atol=6e-4, equal_nan=True)
    assert np.isnan(replica.height[:, :16]).all()  # the tile column that left and came back: unknown on both
    # a snapshot of the moved map builds the same map from nothing
    fresh = ElevationMap.from_update(m.tile_update(0))
    assert fresh.origin == m.origin and np.allclose(fresh.height, m.height, atol=6e-4, equal_nan=True)


def test_an_update_off_the_tile_grid_is_refused_and_changes_nothing():
    m = random_map(2)
    other = m.copy()
    other.origin = (0.01, 0.0)
    update = other.tile_update(0)
    keep = m.copy()
    with pytest.raises(ValueError, match="geometry"):
        m.apply_tiles(update)
    assert m.origin == keep.origin and np.array_equal(m.height, keep.height)


def test_the_pipeline_moves_the_fusion_and_normal_state_with_the_map():
    m = ElevationMap.empty(0.02, (0.0, 6 * TILE), (0.0, 4 * TILE), tile_size=16)
    stages = default_stages()
    pipe = Pipeline(stages)
    misses, pending = pipe.fusion.state.for_map(m)
    misses[30, 40] = 2
    pending[31, 41] = 0.5
    level = next(s for s in stages if hasattr(s, "update")).state.for_map(m)
    level[32, 42] = 0
    assert pipe.move(m, (TILE, 0.0))
    misses, pending = pipe.fusion.state.for_map(m)  # the same arrays, shifted: not reset
    assert misses[30, 40 - 16] == 2 and np.nansum(pending) == 0.5 and pending[31, 41 - 16] == 0.5
    assert next(s for s in stages if hasattr(s, "update")).state.for_map(m)[32, 42 - 16] == 0
    m.move((2 * TILE, 0.0))  # moved behind the pipeline's back: the state starts over rather than misread
    assert not pipe.fusion.state.for_map(m)[0].any()


def test_the_window_recentres_past_recenter_or_for_points_near_the_sensor_it_misses():
    w = RollingWindow((12.0, 12.0), recenter=1.0)
    m = w.empty_map(0.02, 64)
    assert m.shape == (600, 600) and m.origin == (-6.4, -6.4)  # on the world's 1.28 m tile grid
    none = np.zeros((3, 0))
    assert w.target(m, (0.5, 0.0), none) is None  # 0.9 m off centre: stays
    assert w.target(m, (1.0, 0.0), none) == pytest.approx((-5.12, -6.4))  # 1.4 m: one tile
    assert w.target(m, (0.0, -8.0), none) == pytest.approx((-6.4, -14.08))  # far: as many tiles as it takes
    # 0.9 m ahead of centre (the window ends 5.1 m ahead): points 5.3 m ahead move it, points 6 m ahead alone
    # (beyond what a re-centred window always holds) do not
    near = np.array([[5.8], [0.0], [0.0]])
    far = np.array([[6.5], [0.0], [0.0]])
    assert w.target(m, (0.5, 0.0), near) == pytest.approx((-5.12, -6.4))
    assert w.target(m, (0.5, 0.0), far) is None
    # a recenter distance under half a tile still acts as half a tile: no swinging to and fro on a boundary
    jumpy = RollingWindow((12.0, 12.0), recenter=0.0)
    assert jumpy.target(m, (0.25, 0.0), none) is None  # 0.65 m off: past half a tile, not past 0.66
    assert RollingWindow.from_params({"terrain/map/mode": "fixed"}) is None
    with pytest.raises(ValueError, match="mode"):
        RollingWindow.from_params({"terrain/map/mode": "wandering"})


def test_a_replica_follows_a_moved_window_and_takes_the_snapshot_when_it_cannot(router):
    """Over real Zenoh, a map server in this process: an update of a window moved by whole tiles is followed by
    shifting; one whose origin is off the replica's tile grid (a map it cannot follow) makes it take the full
    snapshot instead of refusing updates forever."""
    import threading
    import time

    import zenoh

    from common.model import codec
    from common.terrain.terrain_replica import TerrainReplica

    ns = "mwreplica"
    served = {"map": random_map(3)}
    lock = threading.Lock()

    def on_map(q):
        req, _ = codec.decode(q.payload.to_bytes(), str(q.encoding)) if q.payload is not None else ({}, None)
        with lock:
            m = served["map"]
            since = int(req.get("since_version", 0)) if req.get("map_id") == m.map_id else 0
            reply = m.tile_update(since if since <= m.version else 0)
        q.reply(q.key_expr, codec.encode(reply), encoding=zenoh.Encoding(codec.ENCODING_MSGPACK))

    session = router.session()
    qable = session.declare_queryable(f"{ns}/terrain/map", on_map)
    pub = session.declare_publisher(f"{ns}/terrain/update")
    replica = TerrainReplica(session, ns, retry_interval=0.1)
    try:
        m = served["map"]
        assert replica.wait_for_version(m.version, 10, map_id=m.map_id)
        with lock:
            before = m.version
            m.move((TILE, 0.0))
            pub.put(codec.encode(m.tile_update(before)))
        assert replica.wait_for_version(m.version, 10, map_id=m.map_id)
        assert replica.map.origin == m.origin and replica.stats["resyncs"] == 1
        assert np.allclose(replica.map.height, m.height, atol=6e-4, equal_nan=True)

        with lock:  # the same map id, its window set off the tile grid: no shift explains it
            before = m.version
            m.origin = (m.origin[0] + 0.01, m.origin[1])
            m._place()
            m.mark_changed((0, 1), (0, 1))
            pub.put(codec.encode(m.tile_update(before)))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and replica.map.origin != m.origin:
            time.sleep(0.05)
        assert replica.map.origin == m.origin and replica.version == m.version
        assert replica.stats["resyncs"] >= 2
        assert np.allclose(replica.map.height, m.height, atol=6e-4, equal_nan=True)
    finally:
        replica.close()
        qable.undeclare()
        pub.undeclare()
        session.close()
