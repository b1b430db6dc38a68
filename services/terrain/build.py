"""Build an ElevationMap from simulated scans of a world without Zenoh (for planner tests and benchmarks)."""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from common.pluginlib.params import ParameterSet
from common.sim.lidar import SensorPose, SpinningLidar, head_cameras, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import World
from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages


def _nested(flat: dict) -> dict:
    """{"a/b": 1} as {"a": {"b": 1}}, so parameters may be given by their '/'-path (nested dicts pass as they are)."""
    out: dict = {}
    for key, value in flat.items():
        node = out
        parts = str(key).split("/")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _stage_instances(classes: Iterable[type], ps: ParameterSet) -> list:
    out = []
    for cls in classes:
        stage = cls(cls.__name__, {})
        stage.initialize(ps)
        out.append(stage)
    return out


def _as_pose(p: Any) -> SensorPose:
    return p if isinstance(p, SensorPose) else sensor_pose_for_feet(p)


def build_map_from_scans(world: World, sensor_poses: Iterable[Any], params: dict | ParameterSet | None = None,
                         seed: int = 0, stages: Iterable[type] | None = None) -> ElevationMap:
    """Scan `world` from each pose (a SensorPose, Feet, or (x, y[, yaw]) of the feet midpoint) and fuse the scans.

    Each pose contributes `revolutions` spinning-lidar revolutions plus the head depth camera's two frames, ahead
    and looking down at the feet (`sensors` picks).
    Params (dict or ParameterSet): terrain/resolution, terrain/map/x_range, terrain/map/y_range,
    terrain/sim/revolutions, terrain/sim/sensors, terrain/sim/noise_scale, terrain/sim/artefacts (fraction of
    spurious returns, with mixed pixels at depth discontinuities; 0 = off), plus any stage parameter.
    `stages` (stage classes, in order) replaces the default pipeline.
    """
    ps = params if isinstance(params, ParameterSet) else ParameterSet("build", _nested(params or {}))
    poses = [_as_pose(p) for p in sensor_poses]
    res = float(ps.get("terrain/resolution", 0.02))
    xs = [p.position[0] for p in poses] + [world.goal[0]]
    ys = [p.position[1] for p in poses] + [world.goal[1]]
    x_range = ps.get("terrain/map/x_range", [min(xs) - 2.0, max(xs) + 4.0])
    y_range = ps.get("terrain/map/y_range", [min(ys) - 3.0, max(ys) + 3.0])
    m = ElevationMap.empty(res, tuple(x_range), tuple(y_range))
    pipe = Pipeline(default_stages(ps) if stages is None else _stage_instances(stages, ps))
    rng = np.random.default_rng(seed)
    sensors = list(ps.get("terrain/sim/sensors", ["lidar", "depth"]))
    revolutions = int(ps.get("terrain/sim/revolutions", 2))
    noise_scale = float(ps.get("terrain/sim/noise_scale", 1.0))
    lidar, cams = SpinningLidar(), head_cameras()
    lidar.noise *= noise_scale
    for cam in cams:
        cam.noise *= noise_scale
    artefacts = float(ps.get("terrain/sim/artefacts", 0.0))
    if artefacts > 0:
        lidar, cams = with_artefacts(lidar, artefacts), [with_artefacts(c, artefacts) for c in cams]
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
            pipe.process(m, pts, origin, stamp, pose.yaw, footprint=sensor.footprint)
    return m


def cell_truth(world: World, m: ElevationMap, samples: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) true surface height over each cell's closed footprint (samples x samples points)."""
    h, w = m.shape
    rows, cols = np.mgrid[0:h, 0:w]
    lo, hi = np.full((h, w), np.inf), np.full((h, w), -np.inf)
    ticks = np.linspace(0.0, 1.0, samples)
    for a in ticks:
        for b in ticks:
            z = world.height(m.origin[0] + (cols + a) * m.resolution, m.origin[1] + (rows + b) * m.resolution)
            lo, hi = np.minimum(lo, z), np.maximum(hi, z)
    return lo, hi


def map_errors(world: World, m: ElevationMap, tolerance: float = 0.02, edge_probe: float = 0.06) -> dict:
    """How a fused map compares with the world: a known cell is wrong when its height is more than `tolerance`
    above the highest or below the lowest true height over its footprint. Counts for cells within
    `edge_probe` of an edge (a height jump or a kink) and elsewhere, and wrong by more than 10 cm ("wild")."""
    lo, hi = cell_truth(world, m)
    rows, cols = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    x, y = m.cell_centers(rows, cols)
    known = np.isfinite(m.height)
    near = world.near_edge(x, y, probe=edge_probe)
    over, under = m.height - hi, lo - m.height
    with np.errstate(invalid="ignore"):
        wrong = known & ((over > tolerance) | (under > tolerance))
        wild = known & ((over > 0.1) | (under > 0.1))
    edge_known = int((known & near).sum())
    return {"known": int(known.sum()), "edge_known": edge_known, "edge_wrong": int((wrong & near).sum()),
            "edge_ok_fraction": 1.0 - int((wrong & near).sum()) / max(edge_known, 1),
            "wrong_elsewhere": int((wrong & ~near).sum()), "invented": int((known & (over > tolerance)).sum()),
            "wild": int(wild.sum())}
