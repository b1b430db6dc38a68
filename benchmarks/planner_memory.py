"""The planner's memory over a long walk, without Zenoh: the request sequence of ``long_walk.py`` replayed on the
``Planner`` library, so what grows shows in minutes instead of a 10-minute run of the whole stack.

    python benchmarks/planner_memory.py [--spacing 0.25] [--every 20] [--trace] [--limit N]

The robot's stances run along ``long_trail``'s centre line every ``spacing`` metres. At each stance the sensor
scans from the head (one spinning-lidar revolution and a depth-camera frame, as the sim sensor alternates them)
into the terrain service's rolling 12 x 12 m window (``Pipeline.process`` with the window, so it moves as the
service's does); the planner follows it as its replica does (the tile update applied to its own copy, copied
first when a request was lent it). Then the planner answers what the navigation and step control ask: a body
path to the trail's goal, a goal check, a plan (first solution, then every 4th stance a full one) from the
stance to a sub-goal 2.5 m ahead along the centre line, and an update of that plan. ``--threads`` runs them where
the service does (plans on one worker thread, the rest on a pool of 8); ``--release`` gives the free heap back after
each plan, as the service's worker does (``common.runtime.heap``).

Every ``every`` requests it prints the process's VmRSS, the placement store's resident pages, the step tables
held, and with ``--trace`` tracemalloc's traced bytes and top allocation sites; the last line is one JSON object
{"requests", "moves", "rss_mb": {"start", "end", "max"}, "store_mb": {"start", "end", "max"}, "tables"}.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT)]

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.runtime.heap import release_free_heap
from common.sim.lidar import SpinningLidar, head_cameras, scan, sensor_pose_for_feet
from common.sim.long_trail import CENTRE, GOAL
from common.sim.worlds import make_world
from services.planner import plan_checks, route
from services.planner.heuristic import table_cache
from services.planner.planner import Planner
from services.planner.verdicts.goal_check import check_goals
from services.terrain.config import load_config
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages
from services.terrain.rolling import RollingWindow

AHEAD = 2.5  # m along the centre line from a stance to its plan's sub-goal


def along(points: np.ndarray, s: float) -> tuple[float, float, float]:
    """(x, y, yaw) at arc length ``s`` along a polyline (clamped to its ends)."""
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    s = min(max(s, 0.0), float(lengths.sum()) - 1e-9)
    k = int(np.searchsorted(np.cumsum(lengths), s, side="right"))
    k = min(k, len(seg) - 1)
    t = (s - float(lengths[:k].sum())) / lengths[k]
    p = points[k] + t * seg[k]
    return float(p[0]), float(p[1]), float(math.atan2(seg[k, 1], seg[k, 0]))


def rss_mb() -> float:
    """This process's VmRSS in MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def store_mb(planner: Planner) -> float:
    """Resident MB of the placement store's arrays (the anonymous mappings they live in, from /proc/self/smaps)."""
    st = planner.placements
    arrays = [getattr(st, n, None) for n in ("placed", "values", "dirty")]
    spans = []
    for a in arrays:
        if a is not None and a.size:
            base = a.__array_interface__["data"][0]
            spans.append((base, base + a.nbytes))
    total, current = 0, None
    for line in Path("/proc/self/smaps").read_text().splitlines():
        head = line.split()[0]
        if "-" in head and not head.endswith(":"):
            lo, hi = (int(v, 16) for v in head.split("-"))
            current = (lo, hi)
        elif head == "Rss:" and current is not None and any(lo < current[1] and current[0] < hi for lo, hi in spans):
            total += int(line.split()[1])
    return total / 1024.0


class Walk:
    """The terrain side (a rolling window fused from scans) and the planner side (its replica and requests)."""

    def __init__(self, params_name: str = "default", threads: bool = False, release: bool = False):
        _, terrain_params = load_config()
        self.world = make_world("long_trail")
        self.pipe = Pipeline(default_stages(terrain_params))
        self.window = RollingWindow((12.0, 12.0), 1.0)
        self.map = self.window.empty_map(0.02, 64)
        self.replica = self.map.copy()
        self.lent = False
        self.params = parameter_sets()[params_name]
        self.planner = Planner()
        self.planner.load(self.params)
        self.sep = self.params.get_float("foot/separation", 0.22)
        self.rng = np.random.default_rng(0)
        self.lidar, self.cams = SpinningLidar(), head_cameras()
        self.frames = 0
        self.moves = 0
        self.requests = 0
        self.stamp = 0.0
        self.outcomes: dict[str, int] = {}
        self.release = release
        self.pool = ThreadPoolExecutor(8, thread_name_prefix="q") if threads else None
        self.worker = ThreadPoolExecutor(1, thread_name_prefix="worker") if threads else None

    def feet(self, x: float, y: float, yaw: float) -> Feet:
        return Feet.from_pose(Pose.from_xyz_rpy(x, y, float(self.world.height(x, y)), yaw=yaw), self.sep)

    def sense(self, feet: Feet) -> None:
        """One lidar revolution and one camera frame from the head over ``feet``, fused; the replica follows."""
        pose = sensor_pose_for_feet(feet)
        for sensor in (self.lidar, self.cams[self.frames % len(self.cams)]):
            pts, origin = scan(self.world, pose, sensor, self.rng, revolution=self.frames)
            self.frames += 1
            self.stamp += 0.1
            before = self.map.version
            report = self.pipe.process(self.map, pts, origin, self.stamp, pose.yaw, sensor.footprint, self.window)
            self.moves += int(report.stats.get("moved", 0))
            if self.map.version != before:
                if self.lent:
                    self.replica, self.lent = self.replica.copy(), False
                self.replica.apply_tiles(self.map.tile_update(before))

    def terrain(self) -> Any:
        """The replica's map, lent to a request (copied before its next change)."""
        self.lent = True
        return self.replica

    def serve(self, feet: Feet, sub_goal: Pose, full: bool) -> None:
        """What one stance asks of the planner: body path, goal check, plan, plan update."""
        terrain = self.terrain()
        goal = Pose.from_xyz_rpy(GOAL[0], GOAL[1], float(self.world.height(GOAL[0], GOAL[1])), yaw=GOAL[2])
        self.call(True, route.body_path_reply, {"start": feet.to_dict(), "goal": goal.to_dict(), "max_time": 0.2},
                  self.planner, terrain, feet)
        self.call(True, check_goals, self.planner, terrain, feet, [sub_goal], "3d", connected=True)
        res = self.call(False, self.planner.plan, StepPlanRequest(goal=sub_goal, start=feet, max_planning_time=1.0
                                                                  if full else 0.5, first_solution_only=not full),
                        terrain, on_progress=lambda p: None, on_solution=lambda plan, info: plan.to_dict())
        self.requests += 3
        if self.release:
            self.call(False, release_free_heap)
        code = res.status.value if res.status is not None else "OK"
        self.outcomes[code] = self.outcomes.get(code, 0) + 1
        if res.plan is not None:
            self.call(True, plan_checks.update_plan, res.plan, terrain, self.params, ["3d", "validity", "cost"],
                      planner=self.planner)
            self.requests += 1

    def call(self, concurrent: bool, fn: Any, *args: Any, **kwargs: Any) -> Any:
        """``fn`` here, or with ``--threads`` where the service runs it: plans on its one worker thread, the other
        requests on its pool of 8 (so each thread's allocations come from its own malloc arena, as there)."""
        pool = self.pool if concurrent else self.worker
        return fn(*args, **kwargs) if pool is None else pool.submit(fn, *args, **kwargs).result()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.25, help="m between stances along the centre line")
    ap.add_argument("--every", type=int, default=20, help="requests between two samples")
    ap.add_argument("--trace", action="store_true", help="tracemalloc: traced bytes and the top allocation sites")
    ap.add_argument("--top", type=int, default=8, help="allocation sites printed per sample with --trace")
    ap.add_argument("--limit", type=int, default=0, help="stop after this many stances (0: the whole trail)")
    ap.add_argument("--set", default="default", help="planner parameter set")
    ap.add_argument("--threads", action="store_true", help="run the requests on the service's threads")
    ap.add_argument("--release", action="store_true", help="give the free heap back after each plan, as the "
                                                           "planner service's worker does")
    args = ap.parse_args(argv)

    walk = Walk(args.set, args.threads, args.release)
    centre = np.asarray(CENTRE, float)
    length = float(np.hypot(*np.diff(centre, axis=0).T).sum())
    stances = np.arange(0.0, length - 0.5, args.spacing)
    if args.limit:
        stances = stances[:args.limit]
    x, y, yaw = along(centre, 0.0)
    walk.sense(walk.feet(x, y, yaw))
    walk.serve(walk.feet(x, y, yaw), Pose.from_xyz_rpy(*along(centre, AHEAD)[:2], 0.0), True)  # warm-up
    if args.trace:
        tracemalloc.start(12)
    base = tracemalloc.take_snapshot() if args.trace else None
    samples: list[tuple[int, float, float]] = []
    last = -args.every
    t0 = time.monotonic()
    for i, s in enumerate(stances):
        x, y, yaw = along(centre, float(s))
        feet = walk.feet(x, y, yaw)
        walk.sense(feet)
        gx, gy, gyaw = along(centre, float(s) + AHEAD)
        walk.serve(feet, Pose.from_xyz_rpy(gx, gy, float(walk.world.height(gx, gy)), yaw=gyaw), i % 4 == 0)
        if walk.requests - last >= args.every or i == len(stances) - 1:
            last = walk.requests
            rss, smb = rss_mb(), store_mb(walk.planner)
            samples.append((walk.requests, rss, smb))
            tables = len(table_cache._TABLES)
            table_mb = sum(t.counts.nbytes for t in table_cache._TABLES.values()) / 2**20
            line = (f"s {s:5.1f} m  ({x:5.1f}, {y:4.1f})  requests {walk.requests:4d}  moves {walk.moves:3d}  "
                    f"rss {rss:6.1f} MB  store {smb:6.1f} MB  tables {tables:2d} ({table_mb:5.1f} MB)  "
                    f"{time.monotonic() - t0:5.0f} s")
            if args.trace:
                cur, peak = tracemalloc.get_traced_memory()
                line += f"  traced {cur / 2**20:6.1f} MB (peak {peak / 2**20:6.1f})"
            print(line, flush=True)
            if args.trace:
                snap = tracemalloc.take_snapshot()
                for st in snap.compare_to(base, "traceback")[:args.top]:
                    frames = [f for f in st.traceback if str(ROOT) in f.filename][-3:] or list(st.traceback)[-2:]
                    where = " < ".join(f"{Path(f.filename).name}:{f.lineno}" for f in reversed(frames))
                    print(f"    {st.size_diff / 2**20:+7.2f} MB  {st.count_diff:+6d}  {where}", flush=True)
    rss = [r for _, r, _ in samples]
    smb = [m for _, _, m in samples]
    print(json.dumps({"requests": walk.requests, "moves": walk.moves,
                      "rss_mb": {"start": round(rss[0], 1), "end": round(rss[-1], 1), "max": round(max(rss), 1)},
                      "store_mb": {"start": round(smb[0], 1), "end": round(smb[-1], 1), "max": round(max(smb), 1)},
                      "tables": len(table_cache._TABLES), "plans": walk.outcomes}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
