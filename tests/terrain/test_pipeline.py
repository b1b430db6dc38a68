"""The fusion pipeline against exact ground truth, from scans at the start pose and two poses along the way."""
import numpy as np
import pytest

from common.pluginlib.params import ParameterSet
from common.sim.lidar import DepthCamera, SpinningLidar, scan, sensor_pose_for_feet
from common.sim.worlds import World, box, ground, make_world
from common.terrain.terrain_map import ElevationMap
from services.terrain.build import build_map_from_scans
from services.terrain.pipeline import Pipeline, PointCloudError
from services.terrain.plugins import default_stages

POSES = {"flat": [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)],
         "pitch_ramp": [(0.0, 0.0), (1.2, 0.0), (2.4, 0.0)],
         "chevron_hurdle": [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]}


def scan_and_fuse(world, poses, seed=0):
    """(map, raw points of every scan) for a lidar + depth camera at each pose."""
    m = ElevationMap.empty(0.02, (-2.0, 6.0), (-3.0, 3.0))
    pipe = Pipeline(default_stages())
    rng = np.random.default_rng(seed)
    raw = []
    for i, xy in enumerate(poses):
        pose = sensor_pose_for_feet(xy)
        for k, sensor in enumerate((SpinningLidar(), SpinningLidar(), DepthCamera())):
            pts, origin = scan(world, pose, sensor, rng, revolution=k)
            pipe.process(m, pts, origin, stamp=float(i), heading=pose.yaw)
            raw.append(pts)
    return m, np.concatenate(raw)


def truth(m, world):
    rows, cols = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    x, y = m.cell_centers(rows, cols)
    return x, y, world.height(x, y), world.normal(x, y), world.near_edge(x, y, 0.08)


@pytest.fixture(scope="module")
def maps():
    out = {}
    for name, poses in POSES.items():
        w = make_world(name)
        m, raw = scan_and_fuse(w, poses)
        out[name] = (w, m, raw)
    return out


def test_flat_heights_within_a_centimetre(maps):
    w, m, _ = maps["flat"]
    known = np.isfinite(m.height)
    _, _, gt, _, _ = truth(m, w)
    assert known.sum() > 50_000
    assert np.abs(m.height[known] - gt[known]).mean() <= 0.01


def test_ramp_normals_within_three_degrees_away_from_edges(maps):
    w, m, _ = maps["pitch_ramp"]
    _, _, gt, gn, edge = truth(m, w)
    on_ramp = np.isfinite(m.height) & ~edge & (np.abs(gn[..., 2] - np.cos(np.deg2rad(15))) < 1e-6)
    assert on_ramp.sum() > 2000
    cosang = np.clip(np.einsum("ijk,ijk->ij", m.normal[on_ramp][None], gn[on_ramp][None])[0], -1, 1)
    err = np.degrees(np.arccos(cosang))
    assert err.max() <= 3.0
    np.testing.assert_allclose(np.linalg.norm(m.normal[on_ramp], axis=1), 1.0, atol=1e-5)
    assert np.abs(m.height[on_ramp] - gt[on_ramp]).mean() <= 0.01


def test_chevron_block_tops_at_their_true_height(maps):
    w, m, _ = maps["chevron_hurdle"]
    _, _, gt, _, edge = truth(m, w)
    tops = np.isfinite(m.height) & ~edge & (np.abs(gt - 0.15) < 1e-9)
    assert tops.sum() > 300
    err = m.height[tops] - 0.15
    assert abs(err.mean()) <= 0.01 and np.mean(np.abs(err) <= 0.01) >= 0.95
    landing = m.heights_at([[1.0, 0.0], [1.0, 0.11], [2.0, -0.11]])
    np.testing.assert_allclose(landing, 0.15, atol=0.01)


def test_block_tops_keep_level_normals_up_to_their_edges(maps):
    w, m, _ = maps["chevron_hurdle"]
    x, y, gt, gn, near8 = truth(m, w)
    rim = np.isfinite(m.height) & near8 & ~w.near_edge(x, y, 0.03) & (np.abs(gt - 0.15) < 1e-9)
    assert rim.sum() > 500  # block-top cells 3-8 cm from an edge: where a plain plane fit leans 25-40 deg
    err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", m.normal[rim], gn[rim]), -1, 1)))
    assert np.median(err) <= 3.0 and np.percentile(err, 90) <= 8.0


def test_cells_never_seen_stay_unknown(maps):
    for name, (_w, m, raw) in maps.items():
        r, c, inside = m.cell_index(raw[:, 0], raw[:, 1])
        seen = np.zeros(m.shape, bool)
        seen[r[inside], c[inside]] = True
        assert not (np.isfinite(m.height) & ~seen).any(), name
        assert np.isnan(m.normal[~seen]).all() and np.isnan(m.variance[~seen]).all()
        known = np.isfinite(m.height)
        assert (m.variance[known] > 0).all() and (m.variance[known] < 1e-3).all()
        assert set(np.unique(m.stamp[known])) <= {0.0, 1.0, 2.0} and (m.stamp[known] == 2.0).any()
        assert np.isnan(m.heights_at([[-1.9, 2.9], [5.9, -2.9]])).all()  # outside the ROI of every pose


def test_build_map_from_scans_matches_the_world():
    w = make_world("mixed")
    m = build_map_from_scans(w, [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (3.6, 0.0, 0.0)])
    assert m.heights_at([[1.9, 0.0]])[0] == pytest.approx(np.tan(np.deg2rad(15)), abs=0.01)
    assert m.heights_at([[4.2, 0.0]])[0] == pytest.approx(0.15, abs=0.01)
    assert m.x_range[0] <= 0.0 and m.x_range[1] >= 5.0


def test_overhangs_are_not_blended():
    # a 5 cm slab at 0.6-0.65 m over the ground from x 1.5 to 2.0: cells hold the slab top or the ground, nothing in between
    w = World([ground(), box((1.75, 0.0, 0.625), (0.5, 1.0, 0.05))])
    m, _ = scan_and_fuse(w, [(0.0, 0.0)])
    _, _, gt, _, edge = truth(m, w)
    h = m.height[np.isfinite(m.height) & ~edge]
    assert not ((h > 0.05) & (h < 0.58)).any()
    assert m.heights_at([[1.75, 0.0]])[0] == pytest.approx(0.65, abs=0.01)


def test_new_object_replaces_cells_and_removal_needs_repeated_evidence():
    flat, block = make_world("flat"), World([ground(), box((1.5, 0.0, 0.1), (0.4, 0.4, 0.2))])
    m = ElevationMap.empty(0.02, (-1.0, 4.0), (-2.0, 2.0))
    pipe = Pipeline(default_stages())
    rng = np.random.default_rng(3)
    pose = sensor_pose_for_feet((0.0, 0.0))

    def look(world):
        pts, origin = scan(world, pose, DepthCamera(), rng)
        pipe.process(m, pts, origin)
        return m.heights_at([[1.5, 0.0]])[0]

    assert look(flat) == pytest.approx(0.0, abs=0.01)
    look(block)  # a higher surface wins at once where 3 points show it, elsewhere when the next scan agrees
    assert look(block) == pytest.approx(0.2, abs=0.01)
    assert look(flat) == pytest.approx(0.2, abs=0.01)  # one contradicting view does not erase it
    look(flat)
    assert look(flat) == pytest.approx(0.0, abs=0.01)  # the third one does


def test_isolated_outliers_do_not_reach_the_map():
    w = make_world("flat")
    m = ElevationMap.empty(0.02, (-1.0, 4.0), (-2.0, 2.0))
    pipe = Pipeline(default_stages())
    rng = np.random.default_rng(4)
    pts, origin = scan(w, sensor_pose_for_feet((0.0, 0.0)), DepthCamera(), rng)
    spikes = np.column_stack([rng.uniform(0.5, 2.5, 200), rng.uniform(-1, 1, 200), rng.uniform(0.3, 1.0, 200)])
    rep = pipe.process(m, np.concatenate([pts, spikes.astype(np.float32)]), origin)
    assert rep.stats["outliers"] >= 195
    known = np.isfinite(m.height)
    assert np.count_nonzero(m.height[known] > 0.08) <= 5 and known.sum() > 20_000


def test_bad_input_leaves_the_map_unchanged():
    m = ElevationMap.empty(0.02, (-1.0, 4.0), (-2.0, 2.0))
    pipe = Pipeline(default_stages(), max_points=2_000_000)
    origin = [0.0, 0.0, 1.6]
    with pytest.raises(PointCloudError, match="float32 or float64"):
        pipe.process(m, np.zeros((10, 3), np.int32), origin)
    with pytest.raises(PointCloudError, match=r"shape \(N, 3\)"):
        pipe.process(m, np.zeros((10, 2), np.float32), origin)
    with pytest.raises(PointCloudError, match="exceed the limit"):
        pipe.process(m, np.empty((20_000_000, 3), np.float32), origin)
    with pytest.raises(PointCloudError, match="origin"):
        pipe.process(m, np.zeros((10, 3), np.float32), [0.0, np.nan, 1.0])
    assert m.version == 0
    empty = pipe.process(m, np.zeros((0, 3), np.float32), origin)
    nan = pipe.process(m, np.full((100, 3), np.nan, np.float32), origin)
    far = pipe.process(m, np.full((100, 3), 500.0, np.float32), origin)
    assert not (empty.result.changed or nan.result.changed or far.result.changed)
    assert nan.stats["nonfinite"] == 100 and m.version == 0 and not np.isfinite(m.height).any()
    mixed = np.zeros((1000, 3), np.float32)
    mixed[:, 0] = np.linspace(0.5, 2.0, 1000)
    mixed[::10] = np.inf
    rep = pipe.process(m, mixed, origin)
    assert rep.stats["nonfinite"] == 100 and rep.result.changed and m.version == 1


def test_parameters_reach_the_stages():
    ps = ParameterSet("t", {"terrain": {"roi": {"radius": 1.0}}})
    m = ElevationMap.empty(0.02, (-1.0, 4.0), (-2.0, 2.0))
    pts, origin = scan(make_world("flat"), sensor_pose_for_feet((0.0, 0.0)), DepthCamera(), np.random.default_rng(0))
    Pipeline(default_stages(ps)).process(m, pts, origin)
    assert np.isnan(m.heights_at([[1.5, 0.0]])[0]) and np.isfinite(m.heights_at([[0.8, 0.0]])[0])


def test_roi_is_an_ellipse_ahead_of_a_sensor_with_known_heading():
    def seen(m, p):
        g = np.stack(np.meshgrid(np.linspace(-0.1, 0.1, 11), np.linspace(-0.1, 0.1, 11)), -1).reshape(-1, 2)
        return m.known_at(g + p).mean()

    for heading, ahead in ((0.0, np.array([4.4, 0.0])), (np.pi / 2, np.array([0.0, 4.4]))):
        pts = np.column_stack([np.random.default_rng(1).uniform(-7, 7, (200_000, 2)), np.zeros(200_000)])
        m = ElevationMap.empty(0.02, (-7.0, 7.0), (-7.0, 7.0))
        Pipeline(default_stages()).process(m, pts.astype(np.float32), [0.0, 0.0, 1.6], heading=heading)
        side = np.array([-ahead[1], ahead[0]]) * (3.3 / 4.4)
        assert seen(m, ahead) > 0.2 and seen(m, np.zeros(2)) > 0.2
        assert seen(m, -ahead * 0.75) == 0.0  # 3.3 m behind: the ellipse reaches 3 m back
        assert seen(m, side) == 0.0  # and 3 m to the side
