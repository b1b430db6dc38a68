"""ElevationMap: batch lookups, foot placement and tiles, as the planner and the replica use them."""
import numpy as np
import pytest

from common.model import codec
from common.sim.worlds import World, cinder_block, ground, make_world, rasterize
from common.terrain.terrain_map import ElevationMap


def plane_map(a=0.1, b=-0.05, c=0.3) -> ElevationMap:
    m = ElevationMap.empty(0.02, (0.0, 2.0), (-1.0, 1.0))
    rows, cols = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    x, y = m.cell_centers(rows, cols)
    m.height[...] = a * x + b * y + c
    n = np.stack([-a * np.ones_like(x), -b * np.ones_like(x), np.ones_like(x)], -1)
    m.normal[...] = n / np.linalg.norm(n, axis=-1, keepdims=True)
    m.variance[...] = 1e-6
    return m


def test_empty_map_is_unknown_everywhere():
    m = ElevationMap.empty(0.02, (-1.0, 3.0), (-2.0, 2.0))
    assert m.shape == (200, 200) and m.height.dtype == np.float32 and m.stamp.dtype == np.float64
    xy = np.array([[0.0, 0.0], [2.9, 1.9], [10.0, 0.0]])
    assert np.isnan(m.heights_at(xy)).all() and not m.known_at(xy).any() and np.isnan(m.normals_at(xy)).all()


def test_bilinear_heights_are_exact_on_a_plane_and_nan_outside():
    m = plane_map()
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(0.02, 1.98, 500), rng.uniform(-0.98, 0.98, 500)])
    np.testing.assert_allclose(m.heights_at(xy), 0.1 * xy[:, 0] - 0.05 * xy[:, 1] + 0.3, atol=1e-6)
    assert np.isnan(m.heights_at([[-0.1, 0.0], [2.5, 0.0], [1.0, 1.5]])).all()


def test_nearest_cell_where_a_neighbour_is_unknown():
    m = plane_map()
    m.height[50, 51] = np.nan
    x, y = m.cell_centers(50, 50)
    h = m.heights_at([[x + 0.005, y + 0.005]])[0]
    assert h == pytest.approx(float(m.height[50, 50]))  # containing cell, not a blend with NaN
    xu, yu = m.cell_centers(50, 51)
    assert np.isnan(m.heights_at([[xu, yu]])[0])  # the unknown cell itself stays unknown


def test_normals_are_renormalised_unit_vectors():
    m = plane_map()
    m.normal[:, ::2] = [0.0, 0.0, 1.0]  # neighbouring normals differ: a plain blend would be shorter than 1
    n = m.normals_at(np.column_stack([np.linspace(0.1, 1.9, 200), np.zeros(200)]))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert (n[:, 2] > 0).all()


def test_align_feet_on_a_ramp_gives_pitch_and_roll_by_yaw():
    w = make_world("pitch_ramp")
    m = rasterize(w, 0.02, (0.0, 3.6), (-1.0, 1.0))
    p = m.align_feet([1.1, 1.1, 0.3], [0.0, 0.0, 0.0], [0.0, np.pi / 2, 0.0])
    slope = np.deg2rad(15.0)
    assert p.pitch[0] == pytest.approx(-slope, abs=1e-6) and p.roll[0] == pytest.approx(0.0, abs=1e-6)
    assert p.roll[1] == pytest.approx(-slope, abs=1e-6)  # facing +y, uphill is the right side and p.pitch[1] == pytest.approx(0.0, abs=1e-6)
    assert p.z[0] == pytest.approx(0.5 * np.tan(slope), abs=1e-6)
    np.testing.assert_allclose(p.support, 1.0)
    assert (p.max_intrusion < 0.005).all() and p.valid_center.all() and (p.unknown_fraction == 0).all()


def test_align_feet_detects_intrusion_overhang_and_unknown():
    w = World([ground(), cinder_block(1.0, 0.0)])  # block spans x 0.8..1.2, y -0.1..0.1
    m = rasterize(w, 0.02, (0.0, 2.0), (-1.0, 1.0))
    m.height[:, :10] = np.nan  # x < 0.2 unknown
    p = m.align_feet(np.array([1.0, 0.74, 1.15, 0.2, 5.0]), np.zeros(5), np.zeros(5))
    assert p.support[0] == 1.0 and p.z[0] == pytest.approx(0.15)
    assert p.max_intrusion[1] == pytest.approx(0.15, abs=1e-6) and p.support[1] < 0.85  # toe into the block
    assert p.z[2] == pytest.approx(0.15) and p.support[2] == pytest.approx(4 / 6)  # toe hangs over the edge
    assert 0.4 < p.unknown_fraction[3] < 0.6 and p.support[3] < 0.6
    assert not p.valid_center[4] and np.isnan(p.z[4]) and p.support[4] == 0.0


def test_align_feet_is_vectorised_over_many_candidates():
    m = rasterize(make_world("chevron_hurdle"), 0.02, (-0.5, 3.5), (-1.5, 1.5))
    rng = np.random.default_rng(1)
    n = 100
    p = m.align_feet(rng.uniform(0, 3, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n))
    assert len(p) == n and p.normal.shape == (n, 3) and p.support.shape == (n,)
    assert ((p.support >= 0) & (p.support <= 1)).all()


def test_max_height_along_segment_sees_a_block_between_footholds():
    m = rasterize(World([ground(), cinder_block(1.0, 0.0)]), 0.02, (0.0, 2.0), (-1.0, 1.0))
    p0 = np.array([[0.6, 0.0, 0.0], [0.6, 0.5, 0.0], [0.6, 0.15, 0.0]])
    p1 = np.array([[1.4, 0.0, 0.0], [1.4, 0.5, 0.0], [1.4, 0.15, 0.0]])
    h = m.max_height_along_segment(p0, p1, width=0.14)
    np.testing.assert_allclose(h, [0.15, 0.0, 0.15])  # the last band overlaps the block by 2 cm
    lo, hi, n = m.height_range_in_polygon([[0.7, -0.2], [1.3, -0.2], [1.3, 0.2], [0.7, 0.2]])
    assert (lo, hi) == (0.0, pytest.approx(0.15)) and n > 100


def test_tiles_round_trip_through_the_codec():
    src = rasterize(make_world("mixed"), 0.02, (0.0, 3.0), (-1.0, 1.0))
    dst = ElevationMap.from_update(codec.decode(codec.encode(src.tile_update(0)))[0])
    np.testing.assert_allclose(dst.height, src.height, atol=5e-4 + 1e-6)  # the 1 mm quantisation
    np.testing.assert_allclose(dst.normal, src.normal, atol=1e-3)
    assert dst.version == src.version and dst.map_id == src.map_id
    before = src.version
    src.height[10:12, 70:72] = 0.5
    src.mark_cells_changed(np.array([10, 10, 11, 11]), np.array([70, 71, 70, 71]))
    upd = src.tile_update(before)
    assert [(t["row"], t["col"]) for t in upd["tiles"]] == [(0, 1)] and upd["base_version"] == before
    assert [t["count"] for t in upd["tiles"]] == [4]  # only the changed cells travel
    dst.apply_tiles(codec.decode(codec.encode(upd))[0])
    np.testing.assert_allclose(dst.height, src.height, atol=5e-4 + 1e-6)
    assert dst.height[10, 70] == pytest.approx(0.5, abs=1e-6) and dst.version == src.version


def test_apply_tiles_refuses_another_geometry():
    a = ElevationMap.empty(0.02, (0.0, 2.0), (0.0, 2.0))
    b = ElevationMap.empty(0.05, (0.0, 2.0), (0.0, 2.0))
    b.mark_changed((0, 10), (0, 10))
    with pytest.raises(ValueError, match="geometry"):
        a.apply_tiles(b.tile_update(0))


def test_to_dict_from_dict_via_json_and_msgpack():
    m = plane_map()
    m.height[0, 0] = np.nan
    for fmt in ("msgpack", "json"):
        back = ElevationMap.from_dict(codec.decode(codec.encode(m.to_dict(), fmt))[0])
        np.testing.assert_array_equal(back.height, m.height)
        assert back.resolution == m.resolution and back.origin == m.origin


def test_compiled_align_feet_matches_the_numpy_reference_on_a_scanned_map():
    from common.sim.lidar import SpinningLidar, scan, sensor_pose_for_feet
    from common.sim.worlds import make_world
    from services.terrain.pipeline import Pipeline
    from services.terrain.plugins import default_stages
    world = make_world("chevron_hurdle")
    m = ElevationMap.empty(0.02, (-1.0, 4.0), (-1.5, 1.5))
    pts, origin = scan(world, sensor_pose_for_feet((0.0, 0.0)), SpinningLidar(), np.random.default_rng(0))
    Pipeline(default_stages()).process(m, pts, origin, 0.0, heading=0.0)
    rng = np.random.default_rng(4)
    n = 3000  # soles over scan holes, block edges and past the map's border
    x, y, yaw = rng.uniform(-1.3, 4.3, n), rng.uniform(-1.8, 1.8, n), rng.uniform(-np.pi, np.pi, n)
    for kw in ({}, {"foot_size": (0.2, 0.1), "clearance": 0.03, "max_intrusion": 0.0, "samples": (4, 3)}):
        got, ref = m.align_feet(x, y, yaw, **kw), m.align_feet_reference(x, y, yaw, **kw)
        assert 0.05 < got.valid_center.mean() < 0.9
        for field in ("z", "roll", "pitch", "normal", "support", "max_intrusion", "unknown_fraction", "valid_center"):
            np.testing.assert_allclose(getattr(got, field), getattr(ref, field), atol=1e-12, err_msg=field)


def test_compiled_known_cell_matches_known_at():
    """Points on cell edges, in holes and past every border of the map: the compiled cell test (what sole
    kernels read the map's ``sole_buffers`` with) says what ``known_at`` says."""
    from common.terrain.align_kernel import known_cell
    rng = np.random.default_rng(9)
    m = ElevationMap.empty(0.02, (-0.5, 1.5), (0.3, 1.3))
    m.height[...] = np.where(rng.random(m.shape) < 0.3, np.nan, rng.normal(0.0, 0.1, m.shape))
    x, y = rng.uniform(-0.7, 1.7, 3000), rng.uniform(0.1, 1.5, 3000)
    x[:500], y[:500] = np.round(x[:500] / 0.02) * 0.02, np.round(y[:500] / 0.02) * 0.02  # on cell edges
    buf = m.sole_buffers()
    got = np.array([known_cell(buf, a, b) for a, b in zip(x, y)])
    want = m.known_at(np.column_stack([x, y]))
    np.testing.assert_array_equal(got, want)
    assert 0.2 < want.mean() < 0.6
