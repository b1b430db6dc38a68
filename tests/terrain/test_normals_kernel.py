"""The streamed summed-area plane fit against a direct least-squares fit of each cell's window."""
import numpy as np

from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import estimate_normals


def direct_normal(z, i, j, k, res, min_cells):
    """The normal of the least-squares plane through the known cells of (i, j)'s (2k+1)^2 window, or None."""
    win = z[max(i - k, 0):i + k + 1, max(j - k, 0):j + k + 1]
    rr, cc = np.nonzero(np.isfinite(win))
    if len(rr) < min_cells:
        return None
    x, y = (cc + max(j - k, 0)) * res, (rr + max(i - k, 0)) * res
    a, b, _ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), win[rr, cc], rcond=None)[0]
    n = np.array([-a, -b, 1.0])
    return n / np.linalg.norm(n)


def test_plane_fit_normals_match_a_direct_fit_over_holes_and_map_borders():
    rng = np.random.default_rng(3)
    m = ElevationMap.empty(0.02, (0.0, 1.2), (0.0, 0.8))
    h, w = m.shape
    rows, cols = np.mgrid[0:h, 0:w]
    z = 0.3 + 0.004 * cols - 0.002 * rows + 0.01 * np.sin(cols / 5.0) + rng.normal(0, 0.001, (h, w))
    z[rng.random((h, w)) < 0.4] = np.nan  # scan holes, so windows are partly known
    m.height[:] = z.astype(np.float32)
    estimate_normals(m, (0, h), (0, w), radius=0.07, min_cells=6, edge_band=0.0)
    zf = m.height.astype(np.float64)
    checked = 0
    for i, j in zip(rng.integers(0, h, 300), rng.integers(0, w, 300), strict=True):
        ref = direct_normal(zf, i, j, 4, m.resolution, 6)
        if not np.isfinite(zf[i, j]):
            assert np.isnan(m.normal[i, j]).all()
        elif ref is not None:
            np.testing.assert_allclose(m.normal[i, j], ref, atol=2e-4)
            checked += 1
    assert checked > 100
