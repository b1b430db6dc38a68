"""The compiled kernels' shortcuts never change an answer: the upper-body check's window and block bounds (holes
and map edges included), snapping, and sole placement."""
import numpy as np

from services.planner.plugins import collision_kernel


def test_upper_body_block_bound_gives_the_same_answer_as_interpolating_every_sample():
    rng = np.random.default_rng(7)
    height = rng.normal(0.0, 0.02, (60, 80))
    height[20:30, 30:34] = 1.2  # a wall
    height[rng.random(height.shape) < 0.15] = np.nan  # scan holes
    height[:, :5] = np.nan  # an unseen strip at the map edge
    hpad = np.pad(height, 1, constant_values=np.nan)
    bmax = collision_kernel.cell_block_max(hpad)
    n = 3000
    cx, cy = rng.uniform(-0.3, 1.9, n), rng.uniform(-0.3, 1.5, n)  # some boxes reach past the map
    yaw = rng.uniform(-np.pi, np.pi, n)
    u, v = (a.ravel() for a in np.meshgrid(np.linspace(-0.35, 0.35, 8), np.linspace(-0.55, 0.55, 12)))
    limit = rng.uniform(0.0, 1.5, n)
    u, v = np.ascontiguousarray(u), np.ascontiguousarray(v)
    args = (50.0, -0.01, -0.01, cx, cy, yaw, u, v, limit)
    wmax, r = collision_kernel.box_window_max(bmax, u, v, 50.0)
    bounded = collision_kernel.box_clear(hpad, bmax, wmax, r, *args)
    no_window = np.full_like(bmax, np.inf)
    every_sample = collision_kernel.box_clear(hpad, np.full_like(bmax, np.inf), no_window, r, *args)
    assert np.array_equal(bounded, every_sample)
    assert np.array_equal(collision_kernel.box_clear(hpad, bmax, no_window, r, *args), every_sample)
    assert 0.2 < bounded.mean() < 0.95  # both answers occur


def test_snap_unique_matches_snap_cell_key_unique_and_positions():
    from services.planner.core.state import Lattice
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


def test_compiled_sole_placement_matches_the_numpy_one_on_a_scanned_map(params, scanned_maps):
    """Soles anywhere on a scanned staircase (unknown centres, edges to settle and refine, off the map): the
    compiled ``place`` gives every field bit for bit as ``place_reference``."""
    from types import SimpleNamespace

    from services.planner.plugins.terrain_model import ElevationTerrainModel
    _, terrain = scanned_maps("stairs")
    model = ElevationTerrainModel("elevation_terrain_model")
    model.configure(params["default"])
    ctx = SimpleNamespace(terrain=terrain, mode="3d", floor_z=0.0)
    rng = np.random.default_rng(7)
    (x0, x1), (y0, y1) = terrain.x_range, terrain.y_range
    n = 6000
    x, y, yaw = rng.uniform(x0 - 0.2, x1 + 0.2, n), rng.uniform(y0 - 0.2, y1 + 0.2, n), rng.uniform(-3.2, 3.2, n)
    fast, ref = model.place(ctx, x, y, yaw), model.place_reference(ctx, x, y, yaw)
    assert 0.3 < fast.valid.mean() < 0.98 and (fast.support < 0.95).any() and (fast.intrusion > 0).any()
    for f in ("z", "roll", "pitch", "support", "unknown", "intrusion", "valid"):
        assert np.array_equal(getattr(fast, f), getattr(ref, f), equal_nan=True), f
