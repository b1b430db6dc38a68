"""The compact terrain update: the stated quantisation bounds, decoding by an outside client, bad updates."""
import json
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zstandard
from jsonschema import Draft202012Validator

from common.model import codec
from common.terrain.terrain_map import ElevationMap

SCHEMA = Path(__file__).resolve().parents[2] / "schemas" / "terrain_update.json"


def random_map(seed: int, shape=(150, 200)) -> ElevationMap:
    """A map with rough heights over a wide range, tilted normals, variances, stamps and unknown cells."""
    rng = np.random.default_rng(seed)
    h, w = shape
    m = ElevationMap.empty(0.02, (-1.0, -1.0 + w * 0.02), (2.0, 2.0 + h * 0.02))
    z = rng.uniform(-5.0, 5.0) + np.cumsum(rng.normal(0, 0.02, shape), axis=1) + rng.normal(0, 0.3, shape)
    n = rng.normal(0, 0.4, (h, w, 3))
    n[..., 2] = np.abs(n[..., 2]) + 0.05
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    unknown = rng.random(shape) < 0.2
    m.height[...] = np.where(unknown, np.nan, z)
    m.normal[...] = np.where(unknown[..., None], np.nan, n)
    m.variance[...] = np.where(unknown, np.nan, 10 ** rng.uniform(-6, -2, shape))
    m.stamp[...] = 1.7e9 + rng.uniform(0, 86400, shape)
    m.mark_changed((0, h), (0, w))
    return m


@pytest.mark.parametrize("seed", range(4))
def test_replica_reconstructs_within_the_stated_bounds(seed):
    src = random_map(seed)
    dst = ElevationMap.from_update(codec.decode(codec.encode(src.tile_update(0)))[0])
    known = np.isfinite(src.height)
    assert (np.isfinite(dst.height) == known).all()
    assert np.abs(dst.height - src.height)[known].max() <= 0.0005 + 1e-5  # height_step / 2 (+ float32 at 5 m)
    assert np.abs(dst.normal[..., :2] - src.normal[..., :2])[known].max() <= 1 / 65534 + 1e-7
    assert np.abs(np.linalg.norm(dst.normal[known], axis=1) - 1).max() < 1e-5
    rel = np.sqrt(dst.variance[known] / src.variance[known]) - 1
    assert np.abs(rel).max() <= 2 ** -11
    assert np.abs(dst.stamp - src.stamp)[known].max() <= 86400 * 2 ** -24


def test_an_incremental_update_carries_only_the_changed_cells():
    src = random_map(7)
    dst = ElevationMap.from_update(src.tile_update(0))
    before = src.version
    rows, cols = np.array([3, 3, 140]), np.array([5, 6, 190])
    src.height[rows, cols] = [1.25, -2.5, 7.0]
    src.mark_cells_changed(rows, cols)
    upd = src.tile_update(before)
    assert sum(t["count"] for t in upd["tiles"]) == 3 and len(upd["tiles"]) == 2
    assert len(codec.encode(upd)) < 1500
    dst.apply_tiles(upd)
    np.testing.assert_allclose(dst.height[rows, cols], [1.25, -2.5, 7.0], atol=5e-4)
    assert dst.version == src.version


def test_a_tile_spanning_more_than_int16_millimetres_coarsens_its_step():
    m = ElevationMap.empty(0.02, (0.0, 1.28), (0.0, 1.28))
    m.height[...] = 0.0
    m.height[0, 0], m.height[5, 5] = -40.0, 45.0
    m.mark_changed((0, 64), (0, 64))
    upd = m.tile_update(0)
    back = ElevationMap.from_update(upd)
    step = float(np.frombuffer(zstandard.ZstdDecompressor().decompress(upd["height_step"]["data"]), "<f4")[0])
    assert step == pytest.approx(0.002)
    assert np.abs(back.height - m.height).max() <= step / 2 + 1e-5


def decode_like_an_outside_client(payload: bytes) -> dict:
    """Decode an update with msgpack, numpy, zstandard and the schema's description only (no project code)."""
    schema = json.loads(SCHEMA.read_text())
    msg = msgpack.unpackb(payload, raw=False)
    Draft202012Validator(schema).validate(msg)
    props = schema["properties"]
    assert msg["format"] == props["format"]["const"]

    def arr(d):
        data = d["data"]
        if d.get("compression") == "zstd":
            data = zstandard.ZstdDecompressor().decompress(data)
        return np.frombuffer(data, dtype=np.dtype(d["dtype"]).newbyteorder("<")).reshape(d["shape"])

    ts = msg["tile_size"]
    rows, cols = [], []
    for t, tile in enumerate(msg["tiles"]):
        bits = np.unpackbits(arr(msg["mask"])[t])[: ts * ts].reshape(ts, ts)
        r, c = np.nonzero(bits)
        rows.append(r + tile["row"] * ts)
        cols.append(c + tile["col"] * ts)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    tile_of = np.repeat(np.arange(len(msg["tiles"])), [t["count"] for t in msg["tiles"]])
    q = arr(msg["height"]).astype(float)
    h = (arr(msg["height_base"])[tile_of] + q) * arr(msg["height_step"])[tile_of]
    h[q == msg["unknown"]] = np.nan
    qn = arr(msg["normal"])
    nxy = np.where(qn == msg["unknown"], np.nan, qn / msg["normal_scale"])  # unknown in either component: no normal
    n = np.column_stack([nxy, np.sqrt(1 - (nxy ** 2).sum(axis=1))])
    grid = np.full(msg["shape"], np.nan)
    grid[rows, cols] = h
    normals = np.full(tuple(msg["shape"]) + (3,), np.nan)
    normals[rows, cols] = n
    return {"height": grid, "normal": normals, "variance": arr(msg["sigma"]).astype(float) ** 2,
            "stamp": msg["stamp_base"] + arr(msg["stamp_offset"]), "rows": rows, "cols": cols}


def test_an_outside_client_decodes_an_update_from_the_schema_alone():
    src = random_map(3)
    out = decode_like_an_outside_client(codec.encode(src.tile_update(0)))
    known = np.isfinite(src.height)
    assert (np.isfinite(out["height"]) == known).all()
    assert np.abs(out["height"] - src.height)[known].max() <= 0.0005 + 1e-5
    assert np.abs(out["normal"] - src.normal)[known].max() < 1e-3
    r, c = out["rows"], out["cols"]
    np.testing.assert_allclose(out["variance"], src.variance[r, c], rtol=2 ** -10)
    np.testing.assert_allclose(out["stamp"], src.stamp[r, c], atol=0.01)


def test_an_update_from_the_live_pipeline_is_small_and_decodes(mixed_scan_map):
    m, upd = mixed_scan_map
    payload = codec.encode(upd)
    assert len(payload) < 500_000
    out = decode_like_an_outside_client(payload)
    r, c = out["rows"], out["cols"]
    assert np.abs(out["height"][r, c] - m.height[r, c]).max() <= 0.0005 + 1e-6


@pytest.fixture(scope="module")
def mixed_scan_map():
    """A map after a few simulated scans of `mixed`, and the update the last scan produced."""
    from common.sim.lidar import DepthCamera, SpinningLidar, scan, sensor_pose_for_feet
    from common.sim.worlds import make_world
    from services.terrain.pipeline import Pipeline
    from services.terrain.plugins import default_stages
    world, pose, rng = make_world("mixed"), sensor_pose_for_feet((0.0, 0.0, 0.0)), np.random.default_rng(0)
    m = ElevationMap.empty(0.02, (-4.0, 12.0), (-6.0, 6.0))
    pipe = Pipeline(default_stages())
    for k, sensor in enumerate([SpinningLidar(), SpinningLidar(), DepthCamera(), SpinningLidar()]):
        before = m.version
        pts, origin = scan(world, pose, sensor, rng, revolution=k)
        pipe.process(m, pts, origin, float(k), heading=0.0)
    return m, m.tile_update(before)


def bad_updates(good: dict):
    """Updates that must be refused: wrong dtype, a count that disagrees with the mask, a decompression bomb."""
    u = dict(good, height=dict(good["height"], dtype="float32"))
    yield u
    u = dict(good, tiles=[dict(good["tiles"][0], count=good["tiles"][0]["count"] + 1)] + good["tiles"][1:])
    yield u
    bomb = zstandard.ZstdCompressor().compress(bytes(50_000_000))
    yield dict(good, sigma=dict(good["sigma"], data=bomb))
    yield dict(good, tiles=[dict(good["tiles"][0], row=999)] + good["tiles"][1:])


def test_a_bad_update_is_refused_and_changes_nothing():
    src = random_map(5)
    good = src.tile_update(0)
    for bad in bad_updates(good):
        dst = ElevationMap.from_update(src.tile_update(0))
        dst.version = 0
        before = dst.height.copy()
        with pytest.raises((ValueError, zstandard.ZstdError)):
            dst.apply_tiles(bad)
        np.testing.assert_array_equal(dst.height, before)
        assert dst.version == 0


def test_compiled_gather_and_cells_match_their_numpy_references():
    """Whole and incremental updates of rough maps with partial edge tiles, a tile too tall for int16 steps and
    corrupt masks: every array the compiled gather and scatter give, bit for bit as the numpy ones."""
    from common.terrain import update_kernels
    from common.terrain.update_codec import HEIGHT_STEP, cells_reference, gather_reference
    rng = np.random.default_rng(21)
    tall = random_map(8)
    tall.height[10, 10], tall.height[20, 30] = -40.0, 45.0  # one tile spans 85 m: wide at a 1 mm step
    for m in (random_map(6), tall):
        since_all = m.version
        rows, cols = rng.integers(0, m.shape[0], 300), rng.integers(0, m.shape[1], 300)
        m.height[rows[:100], cols[:100]] = np.nan  # some changed cells became unknown
        m.mark_cells_changed(rows, cols)
        tiles = m.changed_tiles(0)
        tr, tc = np.array([t[0] for t in tiles], np.int64), np.array([t[1] for t in tiles], np.int64)
        for since in (0, since_all):
            step = np.where(rng.random(len(tr)) < 0.3, 0.004, HEIGHT_STEP)
            step[(tr == 0) & (tc == 0)] = HEIGHT_STEP  # the tall tile's
            args = (tr, tc, m.tile_size, since, since == 0, m.height, m.normal, m.variance, m.stamp,
                    m.cell_version, step)
            got, want = update_kernels.gather(*args), gather_reference(*args)
            for name, a, b in zip(("counts", "mask", "base", "q", "qn", "sigma", "stamps", "wide"), got, want,
                                  strict=True):
                assert a.dtype == b.dtype, name
                np.testing.assert_array_equal(a, b, err_msg=name)
            counts, mask = want[0], want[1]
            assert (m is tall and since == 0) == bool(want[-1].any()) and 0 < counts.sum() < m.height.size
            h, w = m.shape
            bad_count = counts.copy()
            bad_count[0] += 1
            off_map = tr.copy()
            off_map[-1] += 10
            extra = mask.copy()
            extra[0, -1] |= 1  # a bit past the tile's ts * ts cells: not read
            for cargs in ((mask, tr, tc, h, w, counts), (mask, tr, tc, h, w, bad_count),
                          (mask, off_map, tc, h, w, counts), (extra, tr, tc, h, w, counts),
                          (mask, tr, tc, h - 5, w, counts)):
                mk, a, b, hh, ww, n = cargs
                got = update_kernels.cells(mk, a, b, m.tile_size, hh, ww, n)
                want_cells = cells_reference(mk, a, b, m.tile_size, hh, ww, n)
                for x, y in zip(got, want_cells, strict=True):
                    np.testing.assert_array_equal(x, y)
