"""normal_kernels.plane_normals against its numpy reference on random height maps and on maps fused from lidar
scans, where the cells a scan moved are many and spread (the benchmark's 10k-point case)."""
import numpy as np
import pytest

from common.sim.lidar import SpinningLidar, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import make_world
from common.terrain.terrain_map import ElevationMap
from services.terrain import normal_kernels, normal_reference
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages

ARGS = (4, 0.02, 6, 0.04, 0.01, 0.5 / 32767)  # k, res, min_cells, edge_band, edge_rms, tol
TAIL = (0.002, 0.25, 1.5, 2.0)  # noise, min_spread, kink, agree


def _random_heights(rng: np.random.Generator, h: int = 48, w: int = 64) -> np.ndarray:
    """Rolling ground with blocks, a ramp, height noise and scan holes (rows of them, as far scan lines leave)."""
    rows, cols = np.mgrid[0:h, 0:w]
    z = 0.05 * np.sin(cols / rng.uniform(4, 12)) * np.cos(rows / rng.uniform(4, 12))
    for _ in range(3):
        r, c, s = rng.integers(0, h), rng.integers(0, w), rng.integers(3, 12)
        z = np.where((np.abs(rows - r) < s) & (np.abs(cols - c) < s), z + rng.uniform(0.03, 0.2), z)
    z = z + np.where(cols > w // 2, (cols - w // 2) * 0.02 * np.tan(np.deg2rad(20)), 0.0)
    z = z + rng.normal(0.0, 0.002, (h, w))
    z[rng.random((h, w)) < rng.uniform(0.1, 0.6)] = np.nan
    z[:, (cols[0] % 9) >= 7] = np.nan
    return z.astype(np.float32)


def _layers(shape: tuple[int, int], rng: np.random.Generator) -> list[np.ndarray]:
    return [np.full(shape + (3,), np.nan, np.float32), rng.integers(0, 3, shape).astype(np.uint8),
            np.zeros(shape, np.int32), np.zeros((shape[0] // 16 + 1, shape[1] // 16 + 1), np.int64)]


def _call(fn, z: np.ndarray, layers: list[np.ndarray], version: int, box: tuple[int, int, int, int],
          changed: np.ndarray) -> int:
    return int(fn(z, *layers, 16, version, *box, *ARGS, changed, *TAIL))


def _assert_same(got: list[np.ndarray], want: list[np.ndarray]) -> None:
    np.testing.assert_array_equal(np.isnan(got[0]), np.isnan(want[0]))
    np.testing.assert_allclose(np.nan_to_num(got[0]), np.nan_to_num(want[0]), rtol=0, atol=1e-9)
    for g, w in zip(got[1:], want[1:]):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(6))
def test_plane_normals_equal_the_reference_on_random_maps(seed):
    """A full fit of a random map in a sub-box, then a refit around random changed cells (some sparse, some
    clustered) with random per-cell levels: the same normals, levels, versions and count of moved normals."""
    rng = np.random.default_rng(seed)
    z = _random_heights(rng)
    h, w = z.shape
    got, want = _layers(z.shape, rng), None
    want = [a.copy() for a in got]
    box = (int(rng.integers(0, 8)), h - int(rng.integers(0, 8)), int(rng.integers(0, 8)), w - int(rng.integers(0, 8)))
    none = np.empty(0, np.int64)
    assert _call(normal_kernels.plane_normals, z, got, 3, box, none) == _call(normal_reference.plane_normals, z,
                                                                                want, 3, box, none) > 0
    _assert_same(got, want)
    after = z.copy()
    changed = np.unique(np.concatenate([rng.choice(z.size, int(rng.integers(1, 40)), replace=False),
                                        int(rng.integers(0, h - 6)) * w + int(rng.integers(0, w - 6))
                                        + np.add.outer(np.arange(5) * w, np.arange(5)).ravel()])).astype(np.int64)
    after.reshape(-1)[changed] = np.where(np.isfinite(after.reshape(-1)[changed]),
                                          after.reshape(-1)[changed] + rng.normal(0.0, 0.01, changed.size),
                                          rng.uniform(0.0, 0.1, changed.size)).astype(np.float32)
    n_got = _call(normal_kernels.plane_normals, after, got, 4, box, changed)
    n_want = _call(normal_reference.plane_normals, after, want, 4, box, changed)
    assert n_got == n_want > 0
    _assert_same(got, want)


def test_plane_normals_equal_the_reference_on_fused_scans(monkeypatch):
    """The normals stage of the default pipeline over five lidar scans of `mixed` (with artefacts) from poses
    0.3 m apart: its first fit and each refit around the cells a scan moved (with the levels the stage keeps)
    write what the reference writes from the same map."""
    kernel, calls = normal_kernels.plane_normals, []

    def both(*args):
        ref_args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        n_ref = normal_reference.plane_normals(*ref_args)
        n = kernel(*args)
        calls.append(args[17].size)
        assert n == n_ref
        _assert_same(list(args[1:5]), ref_args[1:5])
        return n

    monkeypatch.setattr(normal_kernels, "plane_normals", both)
    world, rng = make_world("mixed"), np.random.default_rng(11)
    sensor = with_artefacts(SpinningLidar(beams=16, azimuth_steps=360))
    m = ElevationMap.empty(0.02, (-0.5, 3.5), (-1.5, 1.5))
    pipe = Pipeline(default_stages())
    for k in range(5):
        pose = sensor_pose_for_feet((0.3 * k, 0.0))
        pts, origin = scan(world, pose, sensor, rng, revolution=k)
        keep = rng.random(len(pts)) < 0.5  # a different half of each revolution's returns, as the 10k stream
        pipe.process(m, pts[keep], origin, float(k), heading=pose.yaw, footprint=sensor.footprint)
    assert len(calls) == 5 and min(calls) > 100  # refits around many moved cells
    assert np.isfinite(m.normal[..., 2]).sum() > 2000, calls
