"""Replanning while walking, at library level: a course's map grows from simulated scans, as in the live loop.

    python benchmarks/replan.py [--runs 3] [--json] [--scenario mixed] [--every 0.5] [--scan-every 0.25]
                                [--budget 1.0] [--profile 25]

A simulated robot walks its plan, its head scanning every ``--scan-every`` metres walked (the map, one map id,
gets a new version per fused scan, a small delta, as the terrain service's 5 Hz scans give the live planner);
after each ``--every`` metres walked (or when the plan is about to end) it replans towards the goal from the
demo's stitching point: the step after the first changeable one, with the foot before it as the other stance
foot, towards the farthest stance on the line to the goal whose feet stand on mapped ground (none 0.3 m ahead
yet: the robot stands and scans again). Each replan is a first-solution request timed three ways:

- ``changed``: the walking robot's Planner, whose last plan was on an older version of the map (the live case);
- ``unchanged``: the same request again to that Planner, on the version it has just planned on (same-run baseline);
- ``fresh``: a new Planner, prepared from scratch (its plan must equal the ``changed`` one: same steps, same cost).

Each plan gets its own copy of the map (as the live replica lends a new object per version). With
``--profile N`` the ``changed`` replans run under cProfile and its N costliest functions (cumulative) follow the
table. Each is timed in wall and in the process's CPU time (the figure that other load on the machine inflates
least). With --json the last line is {"replan_ms": {"median", "p95"}, "replan_cpu_ms": ..., "unchanged_ms": ...,
"fresh_ms": ..., "replans": N, "identical": N}.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks.stats import p50, p95
from common.model.messages import Feet, Pose, StepPlanRequest, StepPlanResult, other_leg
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
        """One head scan from where the feet stand (each frame fused: a new map version each)."""
        pose = lidar.sensor_pose_for_feet(feet)
        for sensor, rev in self.frames:
            pts, origin = lidar.scan(self.world, pose, sensor, self.rng, revolution=rev)
            self.stamp += 0.1
            self.pipe.process(self.map, pts, origin, self.stamp, pose.yaw, footprint=sensor.footprint)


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


@dataclass
class Timings:
    """Milliseconds of each replan, three ways, and whether the warm and the fresh plan agree."""

    changed: list[float] = field(default_factory=list)
    unchanged: list[float] = field(default_factory=list)
    fresh: list[float] = field(default_factory=list)
    changed_cpu: list[float] = field(default_factory=list)  # the process's CPU time: what other load does not inflate
    unchanged_cpu: list[float] = field(default_factory=list)
    fresh_cpu: list[float] = field(default_factory=list)
    identical: int = 0
    differ: list[str] = field(default_factory=list)


def same_plan(a: StepPlanResult, b: StepPlanResult) -> bool:
    """Both found a plan with the same footholds and the same cost."""
    if not (a.ok and b.ok):
        return a.ok == b.ok
    pa = np.array([s.foot.pose.position for s in a.plan.steps])
    pb = np.array([s.foot.pose.position for s in b.plan.steps])
    return pa.shape == pb.shape and bool(np.allclose(pa, pb, atol=1e-9)) and abs(a.plan.cost - b.plan.cost) < 1e-9


def timed(planner: Planner, rq: StepPlanRequest, terrain: ElevationMap,
          prof: cProfile.Profile | None = None) -> tuple[StepPlanResult, float, float]:
    """The result, wall and CPU milliseconds of one plan request."""
    if prof is not None:
        prof.enable()
    t0, c0 = time.perf_counter(), time.process_time()
    res = planner.plan(rq, terrain)
    ms, cpu = (time.perf_counter() - t0) * 1000, (time.process_time() - c0) * 1000
    if prof is not None:
        prof.disable()
    return res, ms, cpu


def walk(name: str, seed: int, args: argparse.Namespace, params: ParameterSet, out: Timings,
         prof: cProfile.Profile | None) -> None:
    """Walk one course with scans and replans, adding each replan's timings to ``out``."""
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
        return
    steps = list(res.plan.steps)
    walked, since_scan, last, i, stood = 0.0, 0.0, np.zeros(2), 0, 0
    while i < len(steps):
        s = steps[i]
        feet = Feet(s.foot, feet.right) if s.foot.leg == "left" else Feet(feet.left, s.foot)
        mid = 0.5 * (feet.left.pose.position[:2] + feet.right.pose.position[:2])
        d = float(np.linalg.norm(mid - last))
        walked, since_scan, last = walked + d, since_scan + d, np.array(mid)
        i += 1
        if since_scan >= args.scan_every:  # the head keeps scanning while the robot walks
            sm.scan(feet)
            since_scan = 0.0
        near_end = i >= len(steps) - 2
        if float(np.hypot(mid[0] - gx, mid[1] - gy)) < 0.1 or (walked < args.every and not near_end):
            continue
        walked = 0.0
        pivot_i = min(i + 1, len(steps) - 1)  # the step after the first changeable one (or the plan's last)
        pivot, before = steps[pivot_i], steps[pivot_i - 1]
        stance = Feet(pivot.foot, before.foot) if pivot.foot.leg == "left" else Feet(before.foot, pivot.foot)
        origin = Pose(np.asarray(pivot.foot.pose.position), np.asarray(pivot.foot.pose.orientation))
        goal = mapped_goal(sm.map, final, origin, sep)
        if goal is None:
            if near_end and stood < 3:  # the robot stands before the plan's end and scans again
                sm.scan(feet)
                stood += 1
                i -= 1
            continue
        stood = 0
        rq = StepPlanRequest(goal=goal, start=stance, start_foot=other_leg(pivot.foot.leg),
                             max_planning_time=args.budget, first_solution_only=True)
        warm, warm_ms, warm_cpu = timed(planner, rq, sm.map.copy(), prof)  # its last plan saw an older version
        _, again_ms, again_cpu = timed(planner, rq, sm.map.copy())
        fresh_planner = Planner()
        fresh_planner.load(params)
        cold, cold_ms, cold_cpu = timed(fresh_planner, rq, sm.map.copy())
        if not warm.ok:
            print(f"# replan at step {pivot.index} failed: {warm.status.value}: {warm.message}", file=sys.stderr)
            continue
        out.changed.append(warm_ms)
        out.unchanged.append(again_ms)
        out.fresh.append(cold_ms)
        out.changed_cpu.append(warm_cpu)
        out.unchanged_cpu.append(again_cpu)
        out.fresh_cpu.append(cold_cpu)
        if same_plan(warm, cold):
            out.identical += 1
        else:
            out.differ.append(f"{name} seed {seed} step {pivot.index} (map version {sm.map.version})")
        steps = steps[:pivot_i + 1] + list(warm.plan.steps)


def _ms(v: float | None) -> str:
    return f"{v:8.1f}ms" if v is not None else f"{'-':>10}"


def _ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:8.2f}" if a is not None and b else f"{'-':>8}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="walks, each with its own sensor noise")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenario", default="mixed", help="course, or several separated by commas")
    ap.add_argument("--every", type=float, default=0.5, help="metres walked between replans")
    ap.add_argument("--scan-every", type=float, default=0.25, help="metres walked between head scans")
    ap.add_argument("--budget", type=float, default=1.0, help="max planning time of a replan (s)")
    ap.add_argument("--parameter-set", default="default")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="profile the changed-map replans and print their N costliest functions")
    args = ap.parse_args(argv)
    params = parameter_sets()[args.parameter_set]
    out = Timings()
    prof = cProfile.Profile() if args.profile else None
    for name in args.scenario.split(","):
        for run in range(args.runs):
            walk(name, run, args, params, out, prof)
    cmd = "python benchmarks/replan.py " + " ".join(argv if argv is not None else sys.argv[1:])
    n = len(out.changed)
    print(f"# {cmd.strip()}  ({args.scenario}, replan every {args.every} m, scan every {args.scan_every} m, "
          f"{n} replans over {args.runs} walks each)")
    print(f"{'replan':<34}{'median':>10}{'p95':>10}{'med / unchanged':>17}{'p95 / unchanged':>17}"
          f"{'cpu median':>12}{'cpu p95':>10}")
    base_med, base_hi = p50(out.unchanged), p95(out.unchanged)
    for label, xs, cpu in (("map changed since the last plan", out.changed, out.changed_cpu),
                           ("map unchanged (same version)", out.unchanged, out.unchanged_cpu),
                           ("fresh planner (from scratch)", out.fresh, out.fresh_cpu)):
        print(f"{label:<34}{_ms(p50(xs))}{_ms(p95(xs))}{_ratio(p50(xs), base_med):>17}{_ratio(p95(xs), base_hi):>17}"
              f"  {_ms(p50(cpu))}{_ms(p95(cpu))}")
    print(f"changed-map plans identical to a fresh planner's: {out.identical}/{n}")
    for d in out.differ:
        print(f"  differs: {d}")
    if prof is not None:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(args.profile)
        print(f"# cProfile of the {n} changed-map replans (cumulative)")
        print("\n".join(line for line in buf.getvalue().splitlines() if line.strip())[:20000])
    if args.json:
        print(json.dumps({"replan_ms": {"median": p50(out.changed), "p95": p95(out.changed)},
                          "replan_cpu_ms": {"median": p50(out.changed_cpu), "p95": p95(out.changed_cpu)},
                          "unchanged_ms": {"median": base_med, "p95": base_hi},
                          "fresh_ms": {"median": p50(out.fresh), "p95": p95(out.fresh)},
                          "replans": n, "identical": out.identical}))
    return 0 if n else 1


if __name__ == "__main__":
    sys.exit(main())
