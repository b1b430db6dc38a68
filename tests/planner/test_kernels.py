"""The compiled upper-body check's block bound never changes its answer, holes and map edges included."""
import numpy as np

from services.planner import kernels


def test_upper_body_block_bound_gives_the_same_answer_as_interpolating_every_sample():
    rng = np.random.default_rng(7)
    height = rng.normal(0.0, 0.02, (60, 80))
    height[20:30, 30:34] = 1.2  # a wall
    height[rng.random(height.shape) < 0.15] = np.nan  # scan holes
    height[:, :5] = np.nan  # an unseen strip at the map edge
    hpad = np.pad(height, 1, constant_values=np.nan)
    bmax = kernels.cell_block_max(hpad)
    n = 3000
    cx, cy = rng.uniform(-0.3, 1.9, n), rng.uniform(-0.3, 1.5, n)  # some boxes reach past the map
    yaw = rng.uniform(-np.pi, np.pi, n)
    u, v = (a.ravel() for a in np.meshgrid(np.linspace(-0.35, 0.35, 8), np.linspace(-0.55, 0.55, 12)))
    limit = rng.uniform(0.0, 1.5, n)
    args = (50.0, -0.01, -0.01, cx, cy, yaw, np.ascontiguousarray(u), np.ascontiguousarray(v), limit)
    bounded = kernels.box_clear(hpad, bmax, *args)
    every_sample = kernels.box_clear(hpad, np.full_like(bmax, np.inf), *args)
    assert np.array_equal(bounded, every_sample)
    assert 0.2 < bounded.mean() < 0.95  # both answers occur


def test_snap_unique_matches_snap_cell_key_unique_and_positions():
    from services.planner.state import Lattice
    lat = Lattice.covering(0.02, 32, (-2.0, 6.0), (-3.0, 3.0))
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, y, yaw = rng.uniform(-2.5, 6.5, 150), rng.uniform(-3.5, 3.5, 150), rng.uniform(-7.0, 7.0, 150)
        x[:30] = np.round(x[:30] / 0.01) * 0.01  # half-cell ties round to even, as np.rint does
        ix, iy, ib, inside = lat.snap(x, y, yaw)
        ck, first = np.unique(lat.cell_key(ix[inside], iy[inside], ib[inside]), return_index=True)
        want = (ck, *lat.positions(ix[inside][first], iy[inside][first], ib[inside][first]))
        for got, ref in zip(lat.snap_unique(x, y, yaw), want, strict=True):
            np.testing.assert_array_equal(got, ref)
