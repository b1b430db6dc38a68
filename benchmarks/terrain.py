"""Terrain speed: fusing scans into the map, batch lookups for the planner, and publish-to-replica latency.

  fuse_ms                 one scan of 10k / 50k / 100k points (mixed scenario) through the default pipeline
                          (validate, ROI crop, voxel, outliers, surface support, veil, top-surface fusion,
                          normals), into a map already holding earlier scans: the service's default map (the
                          rolling 12 x 12 m window, whose re-centring check runs before each scan)
  move_ms                 one move of that window by a tile (map layers and the fusion's state shifted)
  baseline_ms, fuse_ratio a fixed numpy pass over the same points (cell of each point, sort by cell, mean height
                          per cell), timed just before each fusion: this machine's speed at that moment, and
                          fusion as a multiple of it (the ratio means the same from run to run while the
                          milliseconds drift 2x with the machine's load)
  flat_height_mm          the `flat` world fused from scans at three poses 1 m apart (build_map_from_scans):
                          median and p95 of |height - truth| over the known cells, in mm
  update_bytes_per_scan   the encoded terrain/update message each 100k-point scan of `mixed` produces
  align_feet_us           ElevationMap.align_feet for 100 candidate soles (6 x 4 samples), per call
  heights_at_us           ElevationMap.heights_at for 100 positions, per call
  publish_to_replica_ms   a 50k-point scan put on {ns}/terrain/points until a TerrainReplica in this process holds
                          the map version it produced (router, terrain service: separate processes)
  raycast_ms              one simulated depth frame / lidar revolution of `mixed`: the numpy polytope routine
                          against open3d's RaycastingScene (same rays, same run), and their largest disagreement
  edges                   the `gap` world (two 0.3 m platforms, 0.2 m apart) scanned with 2 % artefacts: share of
                          known cells within 6 cm of an edge that are within 2 cm of the truth, and cells of the
                          gap given a surface (the same scans without artefacts beside it)
Reproduce: .venv/bin/python benchmarks/terrain.py [--json] [--runs N] [--fuse-only]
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

from benchmarks import stats
from common.model import codec
from common.sim.lidar import DepthCamera, SpinningLidar, scan, sensor_pose_for_feet
from common.sim.worlds import make_world
from common.terrain.terrain_map import ElevationMap
from common.terrain.terrain_replica import TerrainReplica
from services.terrain.config import load_config
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages
from services.terrain.rolling import RollingWindow

NS = "bench_terrain"
SIZES = {"10k": 10_000, "50k": 50_000, "100k": 100_000}


def summary(xs: list[float]) -> dict[str, float | int | None]:
    return stats.summary(xs, 3)


def scan_pool(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """About 170k points of the mixed scenario seen from the start pose (two lidar revolutions + a depth frame)."""
    world = make_world("mixed")
    pose = sensor_pose_for_feet((0.0, 0.0, 0.0))
    parts = [scan(world, pose, SpinningLidar(), rng, revolution=k)[0] for k in range(2)]
    parts.append(scan(world, pose, DepthCamera(), rng)[0])
    return np.concatenate(parts), pose.position


def baseline_pass(pts: np.ndarray, resolution: float = 0.02) -> np.ndarray:
    """A fixed numpy workload over the points, of the kind fusion does: the cell of each point, a stable sort by
    cell and the mean height per cell. Its time is the machine's speed in this run (it changes only with numpy)."""
    cell = np.floor(pts[:, :2] / resolution).astype(np.int64)
    key = cell[:, 0] * 1_000_003 + cell[:, 1]
    order = np.argsort(key, kind="stable")
    k = key[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    sums = np.add.reduceat(pts[order, 2].astype(np.float64), starts)
    return sums / np.diff(np.r_[starts, len(k)])


def default_map() -> tuple[ElevationMap, RollingWindow | None]:
    """An empty map as the terrain service's defaults make it (rolling window, or the fixed one), and its window."""
    params = load_config()[1]
    window = RollingWindow.from_params(params)
    res, tile = float(params.get("terrain/resolution", 0.02)), int(params.get("terrain/tile_size", 64))
    if window is not None:
        return window.empty_map(res, tile), window
    return ElevationMap.empty(res, tuple(params.get("terrain/map/x_range")), tuple(params.get("terrain/map/y_range")),
                              tile), None


def bench_fuse(runs: int) -> tuple[dict[str, dict[str, float]], dict[str, float], dict[str, dict[str, float]],
                                   dict[str, dict[str, float]], dict[str, float]]:
    """(fuse_ms per size, update_bytes_per_scan of the 100k scans, baseline_ms per size, fuse_ratio per size:
    each scan's fusion time over the baseline pass on the same points timed just before it, move_ms)."""
    from services.terrain.pipeline import warm_up
    warm_up()
    rng = np.random.default_rng(0)
    pool, origin = scan_pool(rng)
    out, sizes, base, ratio = {}, [], {}, {}
    for label, n in SIZES.items():
        m, window = default_map()
        pipe = Pipeline(default_stages())
        times, bases, ratios = [], [], []
        for i in range(runs + 3):
            pts = pool[rng.choice(len(pool), n, replace=False)]
            t0 = time.perf_counter()
            baseline_pass(pts)
            b = (time.perf_counter() - t0) * 1000.0
            before = m.version
            rep = pipe.process(m, pts, origin, float(i), heading=0.0, window=window)
            if i >= 3:
                times.append(rep.duration_ms)
                bases.append(b)
                ratios.append(rep.duration_ms / b)
                if n == 100_000:
                    sizes.append(len(codec.encode(m.tile_update(before))) / 1e6)
        out[label], base[label], ratio[label] = summary(times), summary(bases), summary(ratios)
    moves = []
    tile = m.tile_size * m.resolution
    for i in range(runs):
        t0 = time.perf_counter()
        pipe.move(m, (m.origin[0] + (tile if i % 2 == 0 else -tile), m.origin[1]))
        moves.append((time.perf_counter() - t0) * 1000.0)
    return out, summary(sizes), base, ratio, summary(moves)


def bench_flat_height() -> dict[str, float]:
    """Median and p95 (mm) of the height error of the known cells of the `flat` world fused from scans at three
    poses 1 m apart: how exactly the fusion finds a plane it sees from the robot's first steps."""
    from services.terrain.build import build_map_from_scans
    world = make_world("flat")
    m = build_map_from_scans(world, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)])
    r, c = np.mgrid[0:m.shape[0], 0:m.shape[1]]
    x, y = m.cell_centers(r, c)
    known = np.isfinite(m.height)
    err = np.abs(m.height[known] - world.height(x[known], y[known])) * 1000.0
    return {"median": round(float(np.percentile(err, 50)), 2), "p95": round(float(np.percentile(err, 95)), 2),
            "cells": int(known.sum())}


def bench_raycast(runs: int) -> dict[str, float]:
    from common.sim.lidar import _rot_z, cast_rays
    world, pose = make_world("mixed"), sensor_pose_for_feet((0.0, 0.0, 0.0))
    origin = np.asarray(pose.position, float)
    out: dict[str, float] = {}
    for name, sensor in (("depth", DepthCamera()), ("lidar", SpinningLidar())):
        dirs = sensor.directions(0) @ _rot_z(pose.yaw).T
        cast_rays(world, origin, dirs)
        tn, to = [], []
        for _ in range(max(5, runs // 2)):
            t0 = time.perf_counter()
            a = world.raycast(origin[None, :], dirs)[0]
            tn.append((time.perf_counter() - t0) * 1000.0)
            t0 = time.perf_counter()
            b = cast_rays(world, origin, dirs)
            to.append((time.perf_counter() - t0) * 1000.0)
        ok = np.isfinite(a) & (a <= sensor.max_range)
        out[f"{name}_numpy"] = round(statistics.median(tn), 2)
        out[f"{name}_open3d"] = round(statistics.median(to), 2)
        out[f"{name}_max_diff_m"] = float(f"{np.abs(a[ok] - b[ok]).max():.2e}")
    return out


def bench_edges() -> dict[str, float]:
    from common.sim.worlds import World, box, ground
    from services.terrain.build import build_map_from_scans, map_errors
    world = World([ground(), box((1.6, 0.0, 0.15), (0.8, 1.6, 0.3)), box((2.7, 0.0, 0.15), (1.0, 1.6, 0.3))])
    poses = [(0.0, 0.0, 0.0), (0.6, 0.0, 0.0)]
    out = {}
    for label, art in (("clean", 0.0), ("artefacts", 0.02)):
        m = build_map_from_scans(world, poses, {"terrain/sim/artefacts": art}, seed=1)
        err = map_errors(world, m)
        r, c = np.mgrid[0:m.shape[0], 0:m.shape[1]]
        x, y = m.cell_centers(r, c)
        gap = (x > 2.03) & (x < 2.17) & (np.abs(y) < 0.7)
        out[f"{label}_edge_ok"] = round(err["edge_ok_fraction"], 4)
        out[f"{label}_gap_surface_cells"] = int((np.isfinite(m.height) & gap & (m.height > 0.02)).sum())
        out[f"{label}_wild_cells"] = err["wild"]
        out[f"{label}_known_cells"] = err["known"]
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
    import tempfile

    from common.model.errors import ServiceError
    from common.runtime.client import request_once
    from tests.procs import Router, spawn, stop
    router = Router()
    state = tempfile.mkdtemp(prefix="bench-terrain-")  # a fresh map: not the one a previous run saved
    svc = spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", NS, "--state-dir", state],
                stdout=subprocess.DEVNULL)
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
        import shutil
        shutil.rmtree(state, ignore_errors=True)


def print_fuse(args: argparse.Namespace, fuse: dict, base: dict, ratio: dict, flat: dict, move: dict) -> None:
    """The table's head, its fusion rows (milliseconds, and beside them the multiple of the same run's baseline)
    and the flat world's height error."""
    print("terrain benchmark (2-core machine; reproduce: .venv/bin/python benchmarks/terrain.py"
          f"{' --json' if args.json else ''} --runs {args.runs}{' --fuse-only' if args.fuse_only else ''})")
    print(f"{'measure':<34}{'median':>10}{'p95':>10}  {'x baseline':>10}{'baseline ms':>12}  target")
    for label in SIZES:
        target = {"100k": "<= 20 ms", "10k": "<= 5 ms"}.get(label, "")
        print(f"{'fuse ' + label + ' points (ms)':<34}{fuse[label]['median']:>10.1f}{fuse[label]['p95']:>10.1f}  "
              f"{ratio[label]['median']:>10.2f}{base[label]['median']:>12.2f}  {target}")
    print(f"{'flat height error (mm)':<34}{flat['median']:>10.2f}{flat['p95']:>10.2f}  {flat['cells']:>10d} cells")
    print(f"{'window move by a tile (ms)':<34}{move['median']:>10.1f}{move['p95']:>10.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    ap.add_argument("--runs", type=int, default=20, help="measurements per row (default: 20)")
    ap.add_argument("--fuse-only", action="store_true", help="only the fusion rows (with their baseline) and the flat height error")
    args = ap.parse_args(argv)
    fuse, update_bytes, base, ratio, move = bench_fuse(args.runs)
    flat = bench_flat_height()
    if args.fuse_only:
        print_fuse(args, fuse, base, ratio, flat, move)
        if args.json:
            print(json.dumps({"fuse_ms": fuse, "baseline_ms": base, "fuse_ratio": ratio, "flat_height_mm": flat,
                              "move_ms": move}))
        return 0
    ray = bench_raycast(args.runs)
    edges = bench_edges()
    lookups = bench_lookups()
    filters = bench_outlier_filters(args.runs)
    pub = bench_publish_to_replica(args.runs)
    print_fuse(args, fuse, base, ratio, flat, move)
    print(f"{'update bytes per 100k scan (MB)':<34}{update_bytes['median']:>10.3f}{update_bytes['p95']:>10.3f}  <= 0.5 MB")
    print(f"{'publish to replica, 50k pts (ms)':<34}{pub['median']:>10.1f}{pub['p95']:>10.1f}  <= 50 ms")
    for name in ("depth", "lidar"):
        print(f"{'raycast ' + name + ' numpy / open3d (ms)':<34}{ray[name + '_numpy']:>10.1f}{ray[name + '_open3d']:>10.1f}"
              f"  max diff {ray[name + '_max_diff_m']:.1e} m")
    for label in ("clean", "artefacts"):
        print(f"{'edges ok / gap cells, ' + label:<34}{edges[label + '_edge_ok']:>10.3f}"
              f"{edges[label + '_gap_surface_cells']:>10d}  wild {edges[label + '_wild_cells']}")
    print(f"{'align_feet, 100 soles (us/call)':<34}{lookups['align_feet_100_us']:>10.1f}{'':>10}")
    print(f"{'heights_at, 100 points (us/call)':<34}{lookups['heights_at_100_us']:>10.1f}{'':>10}")
    for name in ("grid", "open3d"):
        label = f"outlier {name}, {filters['points'] // 1000}k voxels (ms)"
        print(f"{label:<34}{filters[name]['median']:>10.1f}{filters[name]['p95']:>10.1f}")
    if args.json:
        print(json.dumps({"fuse_ms": fuse, "baseline_ms": base, "fuse_ratio": ratio, "flat_height_mm": flat, "move_ms": move,
                          "update_bytes_per_scan": {k: round(v * 1e6) for k, v in update_bytes.items()},
                          "publish_to_replica_ms": pub, "raycast_ms": ray, "edges": edges, **lookups,
                          "outlier_filter_ms": filters}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
