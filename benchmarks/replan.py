"""Replanning while walking, at library level: the mixed course, a map that grows from simulated scans.

    python benchmarks/replan.py [--runs 5] [--json] [--scenario mixed] [--every 1.5] [--budget 1.0]

A simulated robot walks its plan, its head scanning every 0.5 m walked (the map, one map id, gets new
versions); after each ``--every`` metres walked (or when the plan, which reaches only as far as the map did,
is about to end) it replans towards the goal from the demo's stitching point: the step after the first
changeable one, with the foot before it as the other stance foot, towards the farthest stance on the line to
the goal whose feet stand on mapped ground (none 0.3 m ahead yet: no replan, the robot walks on). Each replan
is a first-solution request to the same Planner, which keeps what the earlier requests built (placements of
unchanged map tiles, the step table); the same request to a fresh Planner is timed beside it ("cold"). With --json the last line
is {"replan_ms": {"median", "p95"}, "cold_ms": {"median", "p95"}, "replans": N}.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks.stats import percentile
from common.model.messages import Feet, Pose, StepPlanRequest, other_leg
from common.pluginlib.config import parameter_sets
from common.pluginlib.params import ParameterSet
from common.sim import lidar
from common.sim.worlds import make_world
from common.terrain.terrain_map import ElevationMap
from services.planner.planner import Planner
from services.terrain.pipeline import Pipeline
from services.terrain.plugins import default_stages


class ScannedMap:
    """One map, fused scan after scan as the terrain service does (same map id, growing version)."""

    def __init__(self, world, seed: int):
        self.world = world
        gx, gy = world.goal[:2]
        self.map = ElevationMap.empty(0.02, (min(0.0, gx) - 2.0, max(0.0, gx) + 4.0),
                                      (min(0.0, gy) - 3.0, max(0.0, gy) + 3.0))
        self.pipe = Pipeline(default_stages(ParameterSet("replan", {})))
        self.rng = np.random.default_rng(seed)
        cams = lidar.head_cameras() if hasattr(lidar, "head_cameras") else [lidar.DepthCamera()]
        self.frames = [(lidar.SpinningLidar(), 0), (lidar.SpinningLidar(), 1)] + [(c, 0) for c in cams]
        self.stamp = 0.0

    def scan(self, feet: Feet) -> None:
        pose = lidar.sensor_pose_for_feet(feet)
        for sensor, rev in self.frames:
            pts, origin = lidar.scan(self.world, pose, sensor, self.rng, revolution=rev)
            self.stamp += 0.1
            self.pipe.process(self.map, pts, origin, self.stamp, pose.yaw)


def mapped_goal(m: ElevationMap, final: Pose, origin: Pose, sep: float) -> Pose | None:
    """The stance nearest to ``final`` on the line from ``origin`` whose feet stand on mapped ground (the demo's
    rule: plan as far as the map reaches); None when no such stance lies 0.3 m or more ahead of ``origin``."""
    dx, dy = final.x - origin.x, final.y - origin.y
    dist = float(np.hypot(dx, dy))
    for k in range(int(max(dist - 0.3, 0.0) / 0.1) + 1):
        f = 1.0 - k * 0.1 / max(dist, 1e-9)
        cand = Pose.from_xyz_rpy(origin.x + f * dx, origin.y + f * dy, 0.0, yaw=final.yaw)
        feet = Feet.from_pose(cand, sep)
        xs = np.array([feet.left.pose.x, feet.right.pose.x])
        ys = np.array([feet.left.pose.y, feet.right.pose.y])
        fp = m.align_feet(xs, ys, np.full(2, final.yaw))
        if np.all(fp.valid_center) and np.all(fp.unknown_fraction < 0.02) and np.all(fp.support >= 0.95):
            return cand
    return None


def walk(name: str, seed: int, every: float, budget: float, params) -> list[tuple[float, float]]:
    """(replan ms, cold ms) of every replan on one walk of the course."""
    world = make_world(name)
    sep = params.get_float("foot/separation", 0.22)
    planner = Planner()
    planner.load(params)
    sm = ScannedMap(world, seed)
    feet = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
    sm.scan(feet)
    gx, gy, gyaw = world.goal
    final = Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw)
    req = StepPlanRequest(goal=mapped_goal(sm.map, final, Pose.from_xyz_rpy(0, 0, 0), sep) or final, start=feet,
                          max_planning_time=2.0)
    res = planner.plan(req, sm.map.copy())
    if not res.ok:
        print(f"# walk {seed}: first plan failed: {res.status.value}: {res.message}", file=sys.stderr)
        return []
    steps = list(res.plan.steps)
    out = []
    walked, since_scan, last = 0.0, 0.0, np.zeros(2)
    i = 0
    while i < len(steps) - 3:
        s = steps[i]
        feet = Feet(s.foot, feet.right) if s.foot.leg == "left" else Feet(feet.left, s.foot)
        mid = 0.5 * (feet.left.pose.position[:2] + feet.right.pose.position[:2])
        d = float(np.linalg.norm(mid - last))
        walked, since_scan, last = walked + d, since_scan + d, np.array(mid)
        i += 1
        if since_scan >= 0.5:  # the head keeps scanning while the robot walks
            sm.scan(feet)
            since_scan = 0.0
        if walked < every and i < len(steps) - 3:
            continue
        if i >= len(steps) - 2:
            break
        walked = 0.0
        # the demo's stitching point: the step after the first changeable one (the one after the executing one)
        pivot_i = i + 1
        pivot, before = steps[pivot_i], steps[pivot_i - 1]
        stance = Feet(pivot.foot, before.foot) if pivot.foot.leg == "left" else Feet(before.foot, pivot.foot)
        origin = Pose(np.asarray(pivot.foot.pose.position), np.asarray(pivot.foot.pose.orientation))
        goal = mapped_goal(sm.map, final, origin, sep)
        if goal is None:  # nothing mapped far enough ahead yet: walk on (and scan) along the current plan
            continue
        rq = StepPlanRequest(goal=goal, start=stance, start_foot=other_leg(pivot.foot.leg),
                             max_planning_time=budget, first_solution_only=True)
        fresh = Planner()
        fresh.load(params)
        timed = {}
        # each on its own copy of the map (what one caches on it must not help the other), in alternating order
        # (whichever runs first pays for cold CPU caches and fresh pages)
        for who in (("warm", "cold") if len(out) % 2 == 0 else ("cold", "warm")):
            terrain = sm.map.copy()
            t0 = time.perf_counter()
            res = (planner if who == "warm" else fresh).plan(rq, terrain)
            timed[who] = (res, (time.perf_counter() - t0) * 1000)
        (warm, warm_ms), (cold, cold_ms) = timed["warm"], timed["cold"]
        if not warm.ok:
            print(f"# replan at step {pivot.index} failed: {warm.status.value}: {warm.message}", file=sys.stderr)
            continue
        out.append((warm_ms, cold_ms if cold.ok else float("nan")))
        steps = steps[:pivot_i + 1] + list(warm.plan.steps)
    return out


def _nan(v: float | None) -> float:
    return float("nan") if v is None else v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="walks, each with its own sensor noise")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenario", default="mixed")
    ap.add_argument("--every", type=float, default=1.5, help="metres walked between replans")
    ap.add_argument("--budget", type=float, default=1.0, help="max planning time of a replan (s)")
    ap.add_argument("--parameter-set", default="default")
    args = ap.parse_args(argv)
    params = parameter_sets()[args.parameter_set]
    rows: list[tuple[float, float]] = []
    for run in range(args.runs):
        rows += walk(args.scenario, run, args.every, args.budget, params)
    warm = [w for w, _ in rows]
    cold = [c for _, c in rows if np.isfinite(c)]
    cmd = "python benchmarks/replan.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"# {cmd.strip()}  ({args.scenario}, replan every {args.every} m, {len(rows)} replans over {args.runs} "
          "walks, map from scans)")
    print(f"{'':<22}{'median':>10}{'p95':>10}")
    print(f"{'replan (reusing)':<22}{statistics.median(warm) if warm else float('nan'):>8.1f}ms"
          f"{_nan(percentile(warm, 95)):>8.1f}ms")
    print(f"{'replan (fresh planner)':<22}{statistics.median(cold) if cold else float('nan'):>8.1f}ms"
          f"{_nan(percentile(cold, 95)):>8.1f}ms")
    if args.json:
        print(json.dumps({"replan_ms": {"median": statistics.median(warm) if warm else None, "p95": percentile(warm, 95)},
                          "cold_ms": {"median": statistics.median(cold) if cold else None, "p95": percentile(cold, 95)},
                          "replans": len(rows)}))
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
