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
