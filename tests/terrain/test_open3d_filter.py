"""The open3d statistical outlier stage removes isolated returns and keeps the ground."""
import numpy as np

from common.pluginlib.config import plugin_set
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import PluginDatabase, PluginManager
from common.sim.worlds import make_world
from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import Pipeline, make_batch
from services.terrain.plugins import StatisticalOutlierFilter, TerrainPlugin, register


def test_statistical_filter_drops_isolated_points():
    rng = np.random.default_rng(3)
    ground = np.c_[rng.uniform(0, 2, 20000), rng.uniform(-1, 1, 20000), rng.normal(0, 0.005, 20000)]
    spikes = np.c_[rng.uniform(0, 2, 200), rng.uniform(-1, 1, 200), rng.uniform(0.3, 1.0, 200)]
    pts = np.vstack([ground, spikes]).astype(np.float32)
    m = ElevationMap.empty(0.02, (-1, 3), (-2, 2))
    stage = StatisticalOutlierFilter("so", {"neighbors": 20, "std_ratio": 2.0})
    stage.initialize(ParameterSet("t"))
    out = stage.filter(make_batch(pts, [0, 0, 1.6]), m)
    z = out.points[:, 2]
    assert np.count_nonzero(z > 0.2) < 20, "most spikes are gone"
    assert len(out) > 19000, "the ground stays"
    assert out.stats["outliers"] >= 180


def test_open3d_plugin_set_builds_a_map():
    db = register(PluginDatabase())
    pm = PluginManager(db)
    pm.load_set(plugin_set("terrain_open3d", db), "terrain_open3d", ParameterSet("terrain_open3d"))
    pipe = Pipeline(pm.get_plugins(TerrainPlugin))
    world = make_world("flat")
    from common.sim.lidar import DepthCamera, scan, sensor_pose_for_feet
    pose = sensor_pose_for_feet((0.0, 0.0, 0.0))
    pts, origin = scan(world, pose, DepthCamera(), np.random.default_rng(0))
    m = ElevationMap.empty(0.02, (-2, 6), (-3, 3))
    pipe.process(m, pts, origin, 0.0, pose.yaw)
    known = np.isfinite(m.height)
    assert known.sum() > 10000
    assert np.abs(m.height[known]).mean() < 0.01
