"""The terrain's compiled kernels against the plain numpy references their docstrings name."""
import numpy as np
import pytest

from services.terrain import filter_kernels, filter_reference, normal_kernels, normal_reference, plane_fit_kernels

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
