"""Real sensor artefacts (mixed pixels at depth discontinuities, spurious returns) in the simulated sensors, and a
terrain pipeline that stays true to the ground truth at edges and invents no surface over a gap."""
import numpy as np
import pytest

from common.sim.lidar import DepthCamera, SpinningLidar, cast_rays, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import World, box, ground
from services.terrain.build import build_map_from_scans, map_errors

POSES = [(0.0, 0.0, 0.0), (0.6, 0.0, 0.0)]


def gap_world() -> World:
    """Two 0.3 m platforms with a 0.2 m gap between them (ground at 0 in the gap)."""
    return World([ground(), box((1.6, 0.0, 0.15), (0.8, 1.6, 0.3), name="near"),
                  box((2.7, 0.0, 0.15), (1.0, 1.6, 0.3), name="far")], "gap", goal=(3.0, 0.0, 0.0))


def distance_to_surface(world: World, pts: np.ndarray) -> np.ndarray:
    """Height of each point above the true surface under it."""
    return pts[:, 2] - world.height(pts[:, 0], pts[:, 1])


def range_error(world: World, pts: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Each point's range minus the true range along its ray, as a fraction of the true range."""
    d = pts - origin
    r = np.linalg.norm(d, axis=1)
    t = cast_rays(world, origin, d / r[:, None])
    return (r - t) / t


@pytest.mark.parametrize("sensor, mixed_points", [(SpinningLidar(), 10), (DepthCamera(), 50)], ids=["lidar", "depth"])
def test_the_artefacts_appear_only_when_asked_for(sensor, mixed_points):
    w, pose = gap_world(), sensor_pose_for_feet((0.6, 0.0, 0.0))
    clean, origin = scan(w, pose, sensor, np.random.default_rng(0))
    assert (np.abs(range_error(w, clean, origin)) > 0.1).mean() < 0.001  # clean returns lie on a surface
    dusty, _ = scan(w, pose, with_artefacts(sensor, spurious=0.02, mixed_pixels=0.0), np.random.default_rng(0))
    assert 0.015 < (np.abs(range_error(w, dusty, origin)) > 0.14).mean() < 0.025  # 2 %, far off any surface
    mixed, _ = scan(w, pose, with_artefacts(sensor, spurious=0.0, mixed_pixels=0.5), np.random.default_rng(0))
    off = np.abs(range_error(w, mixed, origin) * np.linalg.norm(mixed - origin, axis=1)) > 5 * sensor.noise
    assert off.sum() >= mixed_points
    # they are strung between an edge and the surface behind it: in the air, below the rims (0.3 m)
    lifted = distance_to_surface(w, mixed[off]) > 5 * sensor.noise
    assert lifted.mean() > 0.3 and (mixed[off][lifted, 2] < 0.3 + 5 * sensor.noise).all()


@pytest.fixture(scope="module")
def maps():
    """Maps of the gap world from the same scans with artefacts at 2 %, through the default pipeline and
    through one without the artefact filters."""
    from services.terrain.plugins import PlaneFitNormals, RoiCrop, TopSurfaceFusion, VoxelGridFilter
    w = gap_world()
    dirty = {"terrain/sim/artefacts": 0.02}
    bare = {**dirty, "terrain/roi/min_range": 0.0, "terrain/fusion/confirm_weight": 0.0,
            "terrain/fusion/confirm_new": 0.0}
    return w, {"clean": build_map_from_scans(w, POSES, {}, seed=1),
               "filtered": build_map_from_scans(w, POSES, dirty, seed=1),
               "unfiltered": build_map_from_scans(w, POSES, bare, seed=1,
                                                  stages=[RoiCrop, VoxelGridFilter, TopSurfaceFusion, PlaneFitNormals])}


def test_with_artefacts_the_cells_next_to_edges_stay_within_2_cm(maps):
    w, m = maps
    err = map_errors(w, m["filtered"])
    assert err["edge_known"] > 1000
    clean = map_errors(w, m["clean"])
    # measured 97 % with artefacts and without: the rest is the rim cell that range noise spills a top into
    assert err["edge_ok_fraction"] >= 0.92 and err["edge_ok_fraction"] >= clean["edge_ok_fraction"] - 0.015, err
    assert err["wild"] <= 0.001 * err["known"] and err["known"] >= 0.97 * clean["known"], (err, clean)
    bare = map_errors(w, m["unfiltered"])
    assert bare["edge_ok_fraction"] < err["edge_ok_fraction"] and bare["wild"] > 10 * max(err["wild"], 1), bare


def test_no_surface_is_invented_over_the_gap(maps):
    w, m = maps
    for name, fm in m.items():
        if name == "clean":
            continue
        r, c = np.mgrid[0:fm.shape[0], 0:fm.shape[1]]
        x, y = fm.cell_centers(r, c)
        gap = (x > 2.03) & (x < 2.17) & (np.abs(y) < 0.7)  # the gap, one cell clear of both rims
        high = np.isfinite(fm.height) & gap & (fm.height > 0.02)
        if name == "filtered":
            assert high.sum() == 0, fm.height[high]
        else:
            assert high.sum() > 0  # without the filters the veil spans the gap
