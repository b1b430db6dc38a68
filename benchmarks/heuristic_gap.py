"""How much of the real cost-to-go the admissible heuristic covers, along a plan searched to epsilon = 1.

    python benchmarks/heuristic_gap.py [--scenarios sidestep_1m,turn_180,turn_90] [--budget 20] [--map truth]
                                       [--json]

Per scenario: the plan's cost and whether it is proven optimal, then h / (cost still to pay) at the first
placed foot and averaged over the plan's feet, and the steps the bound counts against the steps left. A
share above 1 would be an overestimate (reported as ``violations``). With --json the last line is
{"scenarios": {NAME: {cost, proven_optimal, share_first, share_mean, violations, h_first, rest_first}}}.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world
from services.planner.placement import foot_pose
from services.planner.planner import Planner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planning import build_map


def gap(planner: Planner, name: str, budget: float, source: str) -> dict:
    world = make_world(name)
    terrain = build_map(world, source)
    gx, gy, gyaw = world.goal
    gz = float(world.height(np.array([gx]), np.array([gy]))[0])
    sep = planner.params.get_float("foot/separation", 0.22)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
    goal = Pose.from_xyz_rpy(gx, gy, gz, 0.0, 0.0, gyaw)
    res = planner.plan(StepPlanRequest(goal=goal, start=start, max_planning_time=budget), terrain)
    if not res.ok:
        return {"error": f"{res.status.value}: {res.message}"}
    env = planner.environment(start, Feet.from_pose(goal, sep), terrain, heuristics=True)
    feet = [foot_pose(s.foot) for s in res.plan.steps]
    costs = [s.cost for s in res.plan.steps]
    shares, hs, rests = [], [], []
    for i in range(1, len(feet) - 1):  # the start stance's h orders nothing; the last foot is the goal
        f, s = feet[i], feet[i - 1]
        a = lambda v: np.array([v])
        h = float(env.heuristic(f.leg, a(f.x), a(f.y), a(f.z), a(f.yaw), s)[0])
        rest = float(sum(costs[i + 1:]))
        hs.append(h), rests.append(rest), shares.append(h / max(rest, 1e-9))
    return {"cost": res.plan.cost, "proven_optimal": bool(res.stats.get("proven_optimal")),
            "share_first": shares[0], "share_mean": float(np.mean(shares)),
            "violations": int(sum(h > r + 1e-9 for h, r in zip(hs, rests))), "h_first": hs[0],
            "rest_first": rests[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="sidestep_1m,turn_180,turn_90,stairs,mixed")
    ap.add_argument("--budget", type=float, default=20.0)
    ap.add_argument("--map", choices=("scans", "truth"), default="truth")
    ap.add_argument("--parameter-set", default="default")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    planner = Planner()
    planner.load(parameter_sets()[args.parameter_set])
    out = {}
    print(f"# python benchmarks/heuristic_gap.py --scenarios {args.scenarios} --budget {args.budget:g} "
          f"--map {args.map}")
    print(f"{'scenario':16s} {'cost':>7s} {'optimal':>8s} {'h first':>8s} {'rest':>7s} {'share':>6s} "
          f"{'mean':>6s} {'over':>5s}")
    for name in args.scenarios.split(","):
        r = gap(planner, name, args.budget, args.map)
        out[name] = r
        if "error" in r:
            print(f"{name:16s} {r['error']}")
            continue
        print(f"{name:16s} {r['cost']:7.3f} {'yes' if r['proven_optimal'] else 'no':>8s} {r['h_first']:8.3f} "
              f"{r['rest_first']:7.3f} {r['share_first']:6.3f} {r['share_mean']:6.3f} {r['violations']:5d}")
    if args.json:
        print(json.dumps({"scenarios": out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
