"""Terrain speed: fusing scans into the map, batch lookups for the planner, and publish-to-replica latency.

  fuse_ms                 one scan of 10k / 50k / 100k points (mixed scenario) through the default pipeline
                          (validate, ROI crop, voxel, outliers, top-surface fusion, normals), into a map already
                          holding earlier scans
  align_feet_us           ElevationMap.align_feet for 100 candidate soles (6 x 4 samples), per call
  heights_at_us           ElevationMap.heights_at for 100 positions, per call
  publish_to_replica_ms   a 50k-point scan put on {ns}/terrain/points until a TerrainReplica in this process holds
                          the map version it produced (router, terrain service: separate processes)
Reproduce: .venv/bin/python benchmarks/terrain.py [--json] [--runs N]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.model import codec  # noqa: E402
from common.sim.lidar import DepthCamera, SpinningLidar, scan, sensor_pose_for_feet  # noqa: E402
from common.sim.worlds import make_world  # noqa: E402
from common.terrain.terrain_map import ElevationMap  # noqa: E402
from common.terrain.terrain_replica import TerrainReplica  # noqa: E402
from services.terrain.pipeline import Pipeline  # noqa: E402
from services.terrain.plugins import default_stages  # noqa: E402

NS = "bench_terrain"
SIZES = {"10k": 10_000, "50k": 50_000, "100k": 100_000}


def p95(xs: list[float]) -> float:
    return sorted(xs)[max(0, int(round(0.95 * len(xs))) - 1)]


def summary(xs: list[float]) -> dict[str, float]:
    return {"median": round(statistics.median(xs), 3), "p95": round(p95(xs), 3)}


def scan_pool(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """About 170k points of the mixed scenario seen from the start pose (two lidar revolutions + a depth frame)."""
    world = make_world("mixed")
    pose = sensor_pose_for_feet((0.0, 0.0, 0.0))
    parts = [scan(world, pose, SpinningLidar(), rng, revolution=k)[0] for k in range(2)]
    parts.append(scan(world, pose, DepthCamera(), rng)[0])
    return np.concatenate(parts), pose.position


def bench_fuse(runs: int) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(0)
    pool, origin = scan_pool(rng)
    out = {}
    for label, n in SIZES.items():
        m = ElevationMap.empty(0.02, (-4.0, 12.0), (-6.0, 6.0))
        pipe = Pipeline(default_stages())
        times = []
        for i in range(runs + 3):
            pts = pool[rng.choice(len(pool), n, replace=False)]
            rep = pipe.process(m, pts, origin, float(i), heading=0.0)
            if i >= 3:
                times.append(rep.duration_ms)
        out[label] = summary(times)
    return out


def bench_outlier_filters(runs: int) -> dict[str, dict[str, float]]:
    """The two outlier stages on the same voxel-filtered 100k-point scan: numpy grid counts vs open3d k-NN."""
    from common.pluginlib.params import ParameterSet
    from services.terrain.pipeline import make_batch
    from services.terrain.plugins import GridOutlierFilter, StatisticalOutlierFilter, VoxelGridFilter

    rng = np.random.default_rng(1)
    pool, origin = scan_pool(rng)
    m = ElevationMap.empty(0.02, (-4.0, 12.0), (-6.0, 6.0))
    batch = VoxelGridFilter("voxel").filter(make_batch(pool[rng.choice(len(pool), 100_000, replace=False)], origin), m)
    out = {}
    for name, stage in (("grid", GridOutlierFilter("grid")), ("open3d", StatisticalOutlierFilter("open3d"))):
        stage.initialize(ParameterSet("bench"))
        times = []
        for _ in range(max(3, runs // 4)):
            t0 = time.perf_counter()
            stage.filter(batch, m)
            times.append((time.perf_counter() - t0) * 1000.0)
        out[name] = summary(times)
    out["points"] = len(batch)
    return out


def bench_lookups(calls: int = 2000) -> dict[str, float]:
    world = make_world("mixed")
    from services.terrain.build import build_map_from_scans
    m = build_map_from_scans(world, [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0)], {"terrain/sim/revolutions": 1})
    rng = np.random.default_rng(1)
    x, y, yaw = rng.uniform(0, 3, 100), rng.uniform(-0.8, 0.8, 100), rng.uniform(-np.pi, np.pi, 100)
    xy = np.column_stack([x, y])
    for _ in range(50):
        m.align_feet(x, y, yaw)
    t0 = time.perf_counter()
    for _ in range(calls):
        m.align_feet(x, y, yaw)
    align = (time.perf_counter() - t0) / calls * 1e6
    t0 = time.perf_counter()
    for _ in range(calls):
        m.heights_at(xy)
    heights = (time.perf_counter() - t0) / calls * 1e6
    return {"align_feet_100_us": round(align, 1), "heights_at_100_us": round(heights, 1)}


def bench_publish_to_replica(runs: int) -> dict[str, float]:
    from tests.procs import Router, spawn, stop
    from common.runtime.service import request_once
    from common.model.errors import ServiceError
    router = Router()
    svc = spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", NS], stdout=subprocess.DEVNULL)
    session = router.session()
    replica = None
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                request_once(session, f"{NS}/terrain/status", timeout=2.0)
                break
            except ServiceError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        replica = TerrainReplica(session, NS)
        replica.wait_for_map(10)
        rng = np.random.default_rng(2)
        pool, origin = scan_pool(rng)
        pub = session.declare_publisher(f"{NS}/terrain/points")
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        times = []
        for i in range(runs + 3):
            pts = pool[rng.choice(len(pool), 50_000, replace=False)]
            payload = codec.encode({"points": pts, "origin": [float(v) for v in origin],
                                    "orientation": [0.0, 0.0, 0.0, 1.0], "stamp": time.time()})
            v0 = replica.version
            t0 = time.perf_counter()
            pub.put(payload)
            if not replica.wait_for_version(v0 + 1, 10.0):
                raise RuntimeError("the replica did not follow")
            if i >= 3:
                times.append((time.perf_counter() - t0) * 1000.0)
            time.sleep(0.15)
        pub.undeclare()
        return summary(times)
    finally:
        if replica is not None:
            replica.close()
        session.close()
        stop(svc)
        router.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    ap.add_argument("--runs", type=int, default=20, help="measurements per row (default: 20)")
    args = ap.parse_args(argv)
    fuse = bench_fuse(args.runs)
    lookups = bench_lookups()
    filters = bench_outlier_filters(args.runs)
    pub = bench_publish_to_replica(args.runs)
    print("terrain benchmark (2-core machine; reproduce: .venv/bin/python benchmarks/terrain.py"
          f"{' --json' if args.json else ''} --runs {args.runs})")
    print(f"{'measure':<34}{'median':>10}{'p95':>10}  target")
    for label in SIZES:
        target = "<= 50 ms" if label == "100k" else ""
        print(f"{'fuse ' + label + ' points (ms)':<34}{fuse[label]['median']:>10.1f}{fuse[label]['p95']:>10.1f}  {target}")
    print(f"{'publish to replica, 50k pts (ms)':<34}{pub['median']:>10.1f}{pub['p95']:>10.1f}  <= 100 ms")
    print(f"{'align_feet, 100 soles (us/call)':<34}{lookups['align_feet_100_us']:>10.1f}{'':>10}")
    print(f"{'heights_at, 100 points (us/call)':<34}{lookups['heights_at_100_us']:>10.1f}{'':>10}")
    for name in ("grid", "open3d"):
        label = f"outlier {name}, {filters['points'] // 1000}k voxels (ms)"
        print(f"{label:<34}{filters[name]['median']:>10.1f}{filters[name]['p95']:>10.1f}")
    if args.json:
        print(json.dumps({"fuse_ms": fuse, "publish_to_replica_ms": pub, **lookups, "outlier_filter_ms": filters}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
