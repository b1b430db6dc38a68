"""The terrain's compiled kernels against the plain numpy references their docstrings name."""
import numpy as np
import pytest

from common.sim.lidar import SpinningLidar, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import make_world
from common.terrain.terrain_map import ElevationMap
from services.terrain import (
    filter_kernels,
    filter_reference,
    fusion_kernels,
    fusion_reference,
    normal_kernels,
    normal_reference,
    pipeline,
    plane_fit_kernels,
    voxel_kernels,
)

RAMP = np.deg2rad(15.0)
ARGS = dict(k=4, res=0.02, min_cells=6, edge_band=0.04, edge_rms=0.01, tol=0.5 / 32767, noise=0.002,
            min_spread=0.25, kink=1.5, agree=2.0)


@pytest.mark.parametrize("with_weights, with_cells", [(True, True), (False, True), (True, False), (False, False)])
def test_select_points_keeps_what_boolean_indexing_keeps(with_weights, with_cells):
    rng = np.random.default_rng(7)
    xyz = rng.normal(size=(3, 500))
    w, c = rng.random(500), rng.integers(0, 10_000, 500)
    keep = rng.random(500) < 0.6
    args = (xyz, w if with_weights else np.empty(0), with_weights, c if with_cells else np.empty(0, np.int64),
            with_cells, keep)
    for got, want in zip(filter_kernels.select_points(*args), filter_reference.select_points(*args)):
        np.testing.assert_array_equal(got, want)


def test_plane_fit_kernels_equal_their_references():
    """The streamed summed-area tables, their box sums, the window fits (some too sparse or too narrow to fit)
    and the band fit at a step give what the whole-box numpy statements give."""
    z = _surface("crest", seed=2).astype(np.float64)
    z[:, 60:] = np.nan
    z[20:, 30] = 0.4  # a step one cell wide
    he, we = z.shape
    ref = float(z[np.isfinite(z)][0])
    t = np.zeros((he + 1, we + 1, 10))  # a ring with a slot per row: every row stays
    for i in range(he):
        plane_fit_kernels.moment_row(t, he + 1, z, ref, i)
    sat = normal_reference.moment_tables(z, ref)
    np.testing.assert_array_equal(t.transpose(2, 0, 1), sat)
    res, k = 0.02, 4
    g, h = np.mgrid[0:he, 0:we]
    want = normal_reference.window_fit(sat, g, h, k, res, 6)
    assert 0 < want[0].sum() < want[0].size
    got = np.zeros((6,) + g.shape)
    for i in range(he):
        for j in range(we):
            ia, ib, ja, jb = max(i - k, 0), min(i + k + 1, he), max(j - k, 0), min(j + k + 1, we)
            assert plane_fit_kernels.box_sum(t, 6, ia, ib, ja, jb) == normal_reference.box_sums(sat, i, j, k)[6]
            got[:, i, j] = plane_fit_kernels.window_fit(t, ia, ib, ja, jb, i, j, res, res * res,
                                                        (0.25 * res * res) ** 2, 6)
    ok = want[0]
    np.testing.assert_array_equal(got[0].astype(bool), ok)
    for q in range(1, 6):
        np.testing.assert_allclose(got[q][ok], want[q][ok], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(got[4][~ok], np.inf)
    cells = [(25, 30)] + [(20 + a, 26 + b) for a, b in zip(*np.nonzero(np.isfinite(z[20:24, 26:30])))]
    for i, j in cells:  # on the step (too narrow to fit) and beside it
        kernel = plane_fit_kernels.band_fit(z, i, j, k, res, res * res, 0.04, (0.25 * res * res) ** 2, 6)
        np.testing.assert_allclose(kernel, normal_reference.band_fit(z, i, j, k, res, 0.04, 6), atol=1e-12)


def _surface(kind: str, seed: int = 0) -> np.ndarray:
    """Heights (40 x 70 cells of 2 cm) that take every path of the normals: a noisy crest with scan holes,
    sparse scan lines (the radius-2k windows), step edges (the band refit)."""
    rng = np.random.default_rng(seed)
    h, w = 40, 70
    rows, cols = np.mgrid[0:h, 0:w]
    x = (cols + 0.5) * 0.02
    if kind == "crest":
        z = np.where(x < 0.6, x * np.tan(RAMP), 0.6 * np.tan(RAMP)) + rng.normal(0.0, 0.002, (h, w))
        z[rng.random((h, w)) < 0.3] = np.nan
    elif kind == "scan_lines":
        z = x * np.tan(RAMP) + rng.normal(0.0, 0.002, (h, w))
        z[(cols % 10) >= 2] = np.nan
    else:  # a block and a bar three cells wide, whose windows all straddle an edge
        block = (np.abs(cols - 25) < 10) & (np.abs(rows - 20) < 8)
        bar = (np.abs(cols - 52) <= 1) & (rows > 5) & (rows < 35)
        z = np.where(block, 0.15, np.where(bar, 0.1, 0.0)) + rng.normal(0.0, 0.001, (h, w))
    return z.astype(np.float32)


def _layers(z: np.ndarray) -> list[np.ndarray]:
    h, w = z.shape
    return [np.full((h, w, 3), np.nan, np.float32), np.full((h, w), 2, np.uint8), np.zeros((h, w), np.int32),
            np.zeros((1, 2), np.int64)]


def _run(fn, z: np.ndarray, layers: list[np.ndarray], changed: np.ndarray, rows=(0, 40), cols=(0, 70)) -> int:
    normal, level, cell_version, tile_versions = layers
    a = ARGS
    return fn(z, normal, level, cell_version, tile_versions, 64, 7, rows[0], rows[1], cols[0], cols[1], a["k"],
              a["res"], a["min_cells"], a["edge_band"], a["edge_rms"], a["tol"], changed, a["noise"],
              a["min_spread"], a["kink"], a["agree"])


def _assert_same(got: list[np.ndarray], want: list[np.ndarray]) -> None:
    np.testing.assert_array_equal(np.isnan(got[0]), np.isnan(want[0]))
    np.testing.assert_allclose(np.nan_to_num(got[0]), np.nan_to_num(want[0]), atol=1e-6)
    for g, w in zip(got[1:], want[1:]):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("kind", ["crest", "scan_lines", "block"])
def test_plane_normals_equal_the_numpy_reference(kind):
    z = _surface(kind)
    got, want = _layers(z), _layers(z)
    n_got = _run(normal_kernels.plane_normals, z, got, np.empty(0, np.int64), rows=(3, 37), cols=(5, 66))
    n_want = _run(normal_reference.plane_normals, z, want, np.empty(0, np.int64), rows=(3, 37), cols=(5, 66))
    assert n_got == n_want > 0
    _assert_same(got, want)
    if kind == "scan_lines":
        assert (got[1] == 1).any()  # the wide windows are taken where lines are sparse


@pytest.mark.parametrize("kind", ["crest", "scan_lines", "block"])
def test_plane_normals_around_changed_cells_equal_the_numpy_reference(kind):
    """After a full fit, a few cells change in two far-apart places (two groups for the kernel, one box for the
    reference): both refit the same cells to the same normals, levels and versions."""
    z = _surface(kind, seed=1)
    got, want = _layers(z), _layers(z)
    none = np.empty(0, np.int64)
    _run(normal_kernels.plane_normals, z, got, none)
    _run(normal_reference.plane_normals, z, want, none)
    after = z.copy()
    changed = np.array([5 * 70 + 6, 6 * 70 + 8, 33 * 70 + 60, 20 * 70 + 30], np.int64)
    after.reshape(-1)[changed] += np.float32(0.01)
    n_got = _run(normal_kernels.plane_normals, after, got, changed)
    n_want = _run(normal_reference.plane_normals, after, want, changed)
    assert n_got == n_want > 0
    _assert_same(got, want)


@pytest.fixture(scope="module")
def scans():
    """Two seeded lidar scans (with mixed pixels and spurious returns) of the `mixed` world from the start and
    from 1.2 m on, each as its batch after the region of interest, and the 2 cm map they fall on."""
    world, rng = make_world("mixed"), np.random.default_rng(3)
    sensor = with_artefacts(SpinningLidar(beams=24, azimuth_steps=600))
    out = []
    for k, x in enumerate((0.0, 1.2)):
        pose = sensor_pose_for_feet((x, 0.0))
        pts, origin = scan(world, pose, sensor, rng, revolution=k)
        batch = pipeline.make_batch(pts, origin, float(k), heading=pose.yaw, footprint=sensor.footprint)
        out.append(pipeline.crop_roi(batch, None, 4.5, -3.0, -0.2, 8.0, 3.0, 1.5, 0.6))
    return out, ElevationMap.empty(0.02, (-0.5, 5.0), (-2.5, 2.5))


def _filtered(batch: pipeline.PointBatch, m: ElevationMap) -> pipeline.PointBatch:
    return pipeline.remove_outliers(pipeline.voxel_filter(batch, m))


@pytest.mark.parametrize("ellipse", [True, False])
def test_roi_mask_keeps_what_the_numpy_statement_keeps(ellipse):
    """Raw points of a scan in the ellipse ahead (or the circle), the z band and the range band (and without
    a range band)."""
    world, rng = make_world("mixed"), np.random.default_rng(5)
    pose = sensor_pose_for_feet((0.5, 0.2, 0.3))
    pts, (ox, oy, oz) = scan(world, pose, SpinningLidar(beams=16, azimuth_steps=400), rng)
    xyz = np.ascontiguousarray(pts.T, np.float64)
    for max_range, min_range in ((8.0, 0.6), (-1.0, 0.0), (-1.0, 1.0)):
        args = (xyz, ox, oy, oz, ellipse, float(np.cos(0.3)), float(np.sin(0.3)), 1.5, 3.5, 2.0 if ellipse else 0.0,
                ox + 0.5, oy, -1.5, -0.2, max_range, min_range)
        got = filter_kernels.roi_mask(*args)
        assert 0 < got.sum() < got.size
        np.testing.assert_array_equal(got, filter_reference.roi_mask(*args))


@pytest.mark.parametrize("with_weights", [True, False])
def test_voxel_grid_averages_what_the_numpy_grouping_averages(scans, with_weights):
    """Voxels of a scan on a map that leaves part of it outside: same voxels in the same (cell, z) order, same
    weights and outside count, centroids equal up to summation order."""
    (batch, _), m = scans
    rng = np.random.default_rng(1)
    w = rng.integers(1, 4, len(batch)).astype(np.float64) if with_weights else np.empty(0)
    args = (batch.xyz, w, with_weights, m.origin[0], m.origin[1], 1.0 / m.resolution, m.shape[0], m.shape[1], 0.02)
    got, want = voxel_kernels.voxel_grid(*args), filter_reference.voxel_grid(*args)
    assert got[3] == want[3] > 0 and len(got[2]) > 1000
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("with_weights, max_cells", [(True, 4_000_000), (False, 4_000_000), (True, 20_000)])
def test_grid_neighbors_counts_what_the_dense_numpy_grid_counts(scans, with_weights, max_cells):
    """Neighbour weights of a scan's voxels, on the requested coarse grid and on one grown to fit max_cells."""
    (batch, _), m = scans
    vox = pipeline.voxel_filter(batch, m)
    args = (np.ascontiguousarray(vox.xyz), vox.weights if with_weights else np.empty(0), with_weights, 0.06,
            max_cells)
    got = filter_kernels.grid_neighbors(*args)
    assert (got < 2.0).any() and (got > 10.0).any()
    np.testing.assert_array_equal(got, filter_reference.grid_neighbors(*args))


@pytest.mark.parametrize("voxels, band", [(False, 0.05), (True, 0.01)])
def test_wall_and_support_masks_equal_the_numpy_statements(scans, voxels, band):
    """Wall cells and surface support of the second scan's points (sorted by cell as the support filter sorts a
    batch the voxel grid has not, or its voxels), on a map the first scan made (so mapped heights support points
    as well as the batch's own)."""
    (first, second), m = scans
    m = m.copy()
    pipeline.fuse_top_surface(m, _filtered(first, m))
    batch = _filtered(second, m) if voxels else pipeline._sorted_by_cell(second, m)
    z, wts = np.ascontiguousarray(batch.xyz[2]), batch.weight_array()
    walls = filter_kernels.wall_cells(z, wts, batch.cells, band, 0.35, np.inf)
    assert (~walls).sum() > 0
    np.testing.assert_array_equal(walls, filter_reference.wall_cells(z, wts, batch.cells, band, 0.35))
    cut = float(np.median(z))
    kept = filter_kernels.wall_cells(z, wts, batch.cells, band, 0.35, cut)
    assert kept.sum() > walls.sum()
    np.testing.assert_array_equal(kept, filter_reference.wall_cells(z, wts, batch.cells, band, 0.35, cut))
    for radius, min_support in ((2, 2), (1, 3)):
        got = filter_kernels.surface_support(z, batch.cells, m.height, radius, 0.04, min_support)
        assert (~got).sum() > 0
        np.testing.assert_array_equal(got, filter_reference.surface_support(z, batch.cells, m.height, radius, 0.04,
                                                                            min_support))


def test_veil_mask_equals_the_numpy_ray_walk(scans):
    """The veil of a scan with mixed pixels behind the ramp and the chevron's blocks."""
    (batch, _), m = scans
    batch = pipeline.remove_unsupported(_filtered(batch, m), m)
    ox, oy, oz = batch.origin
    args = (np.ascontiguousarray(batch.xyz), batch.cells, m.shape[1], m.origin[0], m.origin[1], m.resolution, ox, oy,
            oz, 0.02, 0.02, batch.footprint, 1.5)
    got = filter_kernels.veil_mask(*args)
    assert (~got).sum() > 0
    np.testing.assert_array_equal(got, filter_reference.veil_mask(*args))


def test_fuse_cells_writes_what_the_numpy_fusion_writes(scans):
    """Three scans fused in turn (new cells, confirmed and waiting surfaces, averaged and contradicted cells)
    write the same cells and layers."""
    (first, second), m = scans
    got, want = m.copy(), m.copy()
    states = [(np.zeros(m.shape, np.uint8), np.full(m.shape, np.nan, np.float32)) for _ in range(2)]
    for v, batch in enumerate((first, second, first), start=1):
        b = _filtered(batch, m)
        written = [fn(b.cells, np.ascontiguousarray(b.xyz[2]), b.weight_array(), mm.height, mm.variance, mm.stamp,
                      misses, pending, mm.cell_version, mm.tile_versions, mm.tile_size, v, float(v), 0.05, 1e-4, 3.0,
                      0.03, 4e-6, 3, 1.0, 0.002, 3.0, 1.0)
                   for fn, mm, (misses, pending) in ((fusion_kernels.fuse_cells, got, states[0]),
                                                     (fusion_reference.fuse_cells, want, states[1]))]
        for g, w in zip(*written):
            assert len(g) > 0
            np.testing.assert_array_equal(g, w)
        np.testing.assert_allclose(got.height, want.height, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got.variance, want.variance, rtol=1e-6)
        for g, w in ((got.stamp, want.stamp), (got.cell_version, want.cell_version),
                     (got.tile_versions, want.tile_versions), *zip(*states)):
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("cells, points", [(60, 5000), (2000, 500), (5000, 300)])
def test_voxel_grid_sorts_by_cell_as_the_reference_over_dense_and_sparse_cell_ranges(cells, points):
    """Points over a map of cells x cells: ids ranging over fewer than 8 per point (the counting sort), over
    thousands per point (the radix sort: two passes, and three for 25 million cells), with ties in z."""
    rng = np.random.default_rng(cells)
    xyz = np.vstack([rng.uniform(-0.05, 1.05, (2, points)) * cells * 0.02,  # some off the map
                     rng.integers(0, 6, points) * 0.01]).astype(np.float64)
    xyz[:, points // 2:] = xyz[:, :points - points // 2]  # repeated points: ties within a cell
    for with_weights in (False, True):
        w = rng.integers(1, 4, points).astype(np.float64) if with_weights else np.empty(0)
        args = (np.ascontiguousarray(xyz), w, with_weights, 0.0, 0.0, 50.0, cells, cells, 0.02)
        got, want = voxel_kernels.voxel_grid(*args), filter_reference.voxel_grid(*args)
        assert got[3] == want[3] > 0
        np.testing.assert_array_equal(got[2], want[2])
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
