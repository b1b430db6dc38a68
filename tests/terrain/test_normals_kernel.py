"""The facet-seeking plane-fit normals (normal_kernels.plane_normals) on synthetic height fields with a known answer."""
import numpy as np
import pytest

from common.terrain.terrain_map import ElevationMap
from services.terrain.normals import estimate_normals

RAMP = np.deg2rad(15.0)


def _map(z: np.ndarray) -> ElevationMap:
    h, w = z.shape
    m = ElevationMap.empty(0.02, (0.0, w * 0.02), (0.0, h * 0.02))
    m.height[:] = z.astype(np.float32)
    return m


def _tilt_deg(m: ElevationMap) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(m.normal[..., 2], -1.0, 1.0)))


def test_a_plane_with_scan_holes_reads_its_exact_normal_up_to_the_map_borders():
    rng = np.random.default_rng(3)
    h, w = 40, 60
    rows, cols = np.mgrid[0:h, 0:w]
    a, b = 0.21, -0.07  # dz/dx, dz/dy
    z = 0.3 + a * cols * 0.02 + b * rows * 0.02
    z[rng.random((h, w)) < 0.4] = np.nan  # scan holes, so windows are partly known
    m = _map(z)
    estimate_normals(m, (0, h), (0, w))
    known = np.isfinite(z)
    assert np.isnan(m.normal[~known]).all()
    truth = np.array([-a, -b, 1.0]) / np.hypot(np.hypot(a, b), 1.0)
    np.testing.assert_allclose(m.normal[known], np.broadcast_to(truth, (known.sum(), 3)), atol=2e-4)


def _crest(noise: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 15 deg ramp up to column 30, level beyond (a crest at x = 0.6 m), with height noise: (z, x of centres)."""
    rng = np.random.default_rng(seed)
    h, w = 40, 60
    x = (np.arange(w) + 0.5) * 0.02
    z = np.where(x < 0.6, x * np.tan(RAMP), 0.6 * np.tan(RAMP))
    return np.tile(z, (h, 1)) + rng.normal(0.0, noise, (h, w)), x


def test_at_a_crest_each_cell_reads_the_facet_it_is_on():
    """A plain window straddling the crest reads a blend (7 deg at the crest); the best-fitting window around a
    cell stays on its facet, so within 2 deg of it from 3 cm off the crest, with 2 mm of height noise."""
    z, x = _crest(0.002)
    m = _map(z)
    estimate_normals(m, (0, z.shape[0]), (0, z.shape[1]))
    tilt = _tilt_deg(m)[8:-8]  # rows away from the map's top and bottom border
    truth = np.where(x < 0.6, 15.0, 0.0)
    off = np.abs(x - 0.6) >= 0.03
    err = np.abs(tilt - truth)[:, off & (x > 0.1) & (x < 1.1)]
    assert err.max() <= 2.0, err.max()
    band = (np.abs(x - 0.6) < 0.03)
    assert tilt[:, band].max() <= 15.0 + 2.0  # never steeper than the steeper facet


def test_sparse_scan_lines_read_their_slope_or_no_normal_never_a_flat_one():
    """A 15 deg slope seen as 2-cell-wide scan lines 20 cm apart (a lidar at grazing incidence): a radius-k
    window holds one line, which pins no slope across it, so wider windows pin it."""
    rng = np.random.default_rng(1)
    h, w = 40, 80
    rows, cols = np.mgrid[0:h, 0:w]
    z = cols * 0.02 * np.tan(RAMP) + rng.normal(0.0, 0.002, (h, w))
    z[(cols % 10) >= 2] = np.nan
    m = _map(z)
    estimate_normals(m, (0, h), (0, w))
    inner = np.zeros((h, w), bool)
    inner[10:-10, 10:-10] = True
    known = inner & np.isfinite(z)
    tilt = _tilt_deg(m)[known]
    assert np.isfinite(tilt).all()
    assert np.abs(tilt - 15.0).max() <= 2.0


def test_a_lone_scan_line_keeps_its_height_without_a_normal():
    z = np.full((30, 30), np.nan)
    z[:, 15] = 0.1
    m = _map(z)
    estimate_normals(m, (0, 30), (0, 30))
    assert np.isfinite(m.height[:, 15]).all() and np.isnan(m.normal[:, 15]).all()


@pytest.mark.parametrize("surface", ["crest", "scan_lines"])
def test_refitting_around_changed_cells_gives_the_full_refit(surface):
    """Incremental refits (with the per-cell level the normals plugin keeps between scans, and without) equal a
    full refit, on a dense crest and on sparse scan lines (whose normals read the radius-2k windows)."""
    z, _ = _crest(0.002, seed=4)
    if surface == "scan_lines":
        z[:, (np.arange(z.shape[1]) % 10) >= 2] = np.nan
    z[5:12, 40:50] = np.nan
    h, w = z.shape
    rng = np.random.default_rng(5)
    changed = np.append(rng.choice(z.size, 12, replace=False), 8 * w + 44)  # and a hole filled in
    after = z.copy()
    after.reshape(-1)[changed[:-1]] += rng.normal(0.0, 0.01, changed.size - 1)
    after[8, 44] = 0.15
    full = _map(after)
    estimate_normals(full, (0, h), (0, w))
    rows, cols = np.divmod(changed, w)
    for kept in (None, np.full((h, w), 2, np.uint8)):
        m = _map(z)
        estimate_normals(m, (0, h), (0, w), level=kept)
        m.height[:] = after.astype(np.float32)
        estimate_normals(m, (int(rows.min()), int(rows.max()) + 1), (int(cols.min()), int(cols.max()) + 1),
                         cells=changed, level=kept)
        np.testing.assert_array_equal(np.isnan(m.normal), np.isnan(full.normal))
        np.testing.assert_allclose(np.nan_to_num(m.normal), np.nan_to_num(full.normal), atol=1e-6)
