"""Step control's check of the queued steps (``planner/update_plan``, mode ``validity``), timed at library level.

    python benchmarks/plan_checks.py [--scenario mixed] [--map FILE --start X Y --goal X Y] [--steps 3 24]
                                     [--repeat 5]

A plan is made on a map fused from simulated scans of ``--scenario`` (or on a saved map file, e.g. a long_trail
run's ``map.fmap``, between ``--start`` and ``--goal``); every run of ``--steps`` queued steps of it is then checked
as step control asks (from the stance before its first step), alternately with the plugins prepared over the
search region round the start (``region``, the path before) and over the checked steps' box (``compact``), and
the two verdicts compared (a step further from the start than the search region reaches, 1.5 m and the plugins'
pads, was read off the clamped edges of the region's grids). It prints per-check milliseconds of both, their ratio,
how far from the start the nearest step with differing verdicts lies, and the load average, and last a JSON line
{"steps": {N: {"region_ms", "compact_ms", "ratio", "checks", "identical", "differ_nearest_m"}}, "load": L}.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.stats import p50
from common.model.messages import Feet, Pose, Step, StepPlan, StepPlanRequest
from common.pluginlib.config import parameter_sets
from services.planner import plan_checks
from services.planner.planner import Planner


def windows(plan: StepPlan, n: int) -> list[StepPlan]:
    """Each run of ``n`` steps of ``plan`` from the stance before its first, as step control's check sends it."""
    feet = {"left": plan.start.left, "right": plan.start.right}
    out = []
    for k, step in enumerate(plan.steps):
        if k + n <= len(plan.steps):
            out.append(StepPlan(id=f"check-{k}", start=Feet(feet["left"], feet["right"]),
                                steps=[Step.from_dict(s.to_dict()) for s in plan.steps[k:k + n]],
                                data={"mode": plan.data.get("mode", "3d")}))
        feet[step.foot.leg] = step.foot
    return out


def course(args: argparse.Namespace) -> tuple[object, Feet, Pose]:
    """(map, start feet, goal) of the run."""
    if args.map:
        from services.terrain.map_store import load_map
        terrain = load_map(args.map)
        (sx, sy, syaw), (gx, gy, gyaw) = args.start, args.goal
    else:
        from common.sim.worlds import make_world
        from services.terrain.build import build_map_from_scans
        world = make_world(args.scenario)
        stops = world.scan_stops(1.5) if world.route else [(x, 0.0, 0.0) for x in (0.0, 1.5, 3.0, 4.5)]
        terrain = build_map_from_scans(world, stops)
        (sx, sy, syaw), (gx, gy, gyaw) = (0.0, 0.0, 0.0), world.goal
    start = Feet.from_pose(Pose.from_xyz_rpy(sx, sy, 0.0, 0.0, 0.0, syaw), 0.22)
    return terrain, start, Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="mixed")
    ap.add_argument("--map", help="a saved map file (.fmap) instead of a scanned scenario")
    ap.add_argument("--start", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "YAW"))
    ap.add_argument("--goal", type=float, nargs=3, default=(3.0, 0.0, 0.0), metavar=("X", "Y", "YAW"))
    ap.add_argument("--steps", type=int, nargs="+", default=[3, 24])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--set", default="default")
    args = ap.parse_args()
    params = parameter_sets()[args.set]
    planner = Planner()
    planner.load(params)
    terrain, start, goal = course(args)
    res = planner.plan(StepPlanRequest(goal=goal, start=start), terrain)
    if res.plan is None:
        sys.exit(f"no plan to check: {res.status} {res.message}")
    plan = res.plan
    print(f"plan of {len(plan.steps)} steps on {args.map or args.scenario}")
    report: dict[str, dict] = {}
    for n in args.steps:
        n = min(n, len(plan.steps))
        times: dict[bool, list[float]] = {False: [], True: []}
        same = checks = 0
        differ: list[float] = []  # how far from the check's start each step whose verdicts differ lies
        for w in windows(plan, n):
            for _ in range(args.repeat):
                outs = {}
                for compact in (False, True):
                    t0 = time.perf_counter()
                    outs[compact] = plan_checks.update_plan(w, terrain, params, ["validity"], planner=planner,
                                                            compact=compact)
                    times[compact].append(1000.0 * (time.perf_counter() - t0))
                checks += 1
                a, b = outs[False]["messages"], outs[True]["messages"]
                same += a == b
                centre = w.start.center()
                for s in w.steps:
                    if a.get(str(s.index)) != b.get(str(s.index)):
                        differ.append(math.hypot(s.foot.pose.x - centre.x, s.foot.pose.y - centre.y))
        region, compact = p50(times[False]), p50(times[True])
        report[str(n)] = {"region_ms": round(region, 2), "compact_ms": round(compact, 2),
                          "ratio": round(region / compact, 2), "checks": checks, "identical": same,
                          "differ_nearest_m": round(min(differ), 2) if differ else None}
        far = f", the others differ only on steps {min(differ):.2f} m or more from the start" if differ else ""
        print(f"{n:3d} steps: region {region:7.2f} ms  compact {compact:7.2f} ms  ratio {region / compact:5.2f}  "
              f"({checks} checks, {same} with identical verdicts{far})")
    load = os.getloadavg()[0]
    print(f"load average {load:.2f}")
    print(json.dumps({"steps": report, "load": round(load, 2)}))


if __name__ == "__main__":
    main()
