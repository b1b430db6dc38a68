"""Build an ElevationMap from simulated scans of a world without Zenoh (for planner tests and benchmarks)."""
from __future__ import annotations

from typing import Any, Iterable

import numpy as np

from common.pluginlib.params import ParameterSet
from common.sim.lidar import SensorPose, SpinningLidar, head_cameras, scan, sensor_pose_for_feet
from common.sim.worlds import World
from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages


def _as_pose(p: Any) -> SensorPose:
    return p if isinstance(p, SensorPose) else sensor_pose_for_feet(p)


def build_map_from_scans(world: World, sensor_poses: Iterable[Any], params: dict | ParameterSet | None = None,
                         seed: int = 0) -> ElevationMap:
    """Scan `world` from each pose (a SensorPose, Feet, or (x, y[, yaw]) of the feet midpoint) and fuse the scans.

    Each pose contributes `revolutions` spinning-lidar revolutions plus the head depth camera's two frames, ahead
    and looking down at the feet (`sensors` picks).
    Params (dict or ParameterSet): terrain/resolution, terrain/map/x_range, terrain/map/y_range,
    terrain/sim/revolutions, terrain/sim/sensors, terrain/sim/noise_scale, plus any stage parameter.
    """
    ps = params if isinstance(params, ParameterSet) else ParameterSet("build", dict(params or {}))
    poses = [_as_pose(p) for p in sensor_poses]
    res = float(ps.get("terrain/resolution", 0.02))
    xs = [p.position[0] for p in poses] + [world.goal[0]]
    ys = [p.position[1] for p in poses] + [world.goal[1]]
    x_range = ps.get("terrain/map/x_range", [min(xs) - 2.0, max(xs) + 4.0])
    y_range = ps.get("terrain/map/y_range", [min(ys) - 3.0, max(ys) + 3.0])
    m = ElevationMap.empty(res, tuple(x_range), tuple(y_range))
    pipe = Pipeline(default_stages(ps))
    rng = np.random.default_rng(seed)
    sensors = list(ps.get("terrain/sim/sensors", ["lidar", "depth"]))
    revolutions = int(ps.get("terrain/sim/revolutions", 2))
    noise_scale = float(ps.get("terrain/sim/noise_scale", 1.0))
    lidar, cams = SpinningLidar(), head_cameras()
    lidar.noise *= noise_scale
    for cam in cams:
        cam.noise *= noise_scale
    stamp = 0.0
    for pose in poses:
        frames = []
        if "lidar" in sensors:
            frames += [(lidar, k) for k in range(revolutions)]
        if "depth" in sensors:
            frames += [(cam, 0) for cam in cams]
        for sensor, rev in frames:
            pts, origin = scan(world, pose, sensor, rng, revolution=rev)
            stamp += 0.1
            pipe.process(m, pts, origin, stamp, pose.yaw)
    return m
