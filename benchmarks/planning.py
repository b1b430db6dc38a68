"""Footstep planning benchmark on the DRC-like scenarios, terrain fused from simulated scans, robot atlas.

    python benchmarks/planning.py [--runs 5] [--json] [--parameter-set default] [--scenarios flat,mixed]
                                  [--budget 5] [--param informed_heuristic/scale=0.9]

Prints a table beside the original framework's Table I (Stumpf et al. 2014); with --json the last line is
{"scenarios": {NAME: {time_to_first_s, time_to_eps1_s, steps, expansions, successors_per_s, cost}}}.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from common.pluginlib.config import parameter_sets  # noqa: E402
from common.model.messages import Feet, Pose, StepPlanRequest  # noqa: E402
from common.sim.worlds import make_world  # noqa: E402
from services.planner.planner import Planner  # noqa: E402
from services.terrain.build import build_map_from_scans  # noqa: E402

SCENARIOS = ("flat", "pitch_ramp", "chevron_hurdle", "mixed")
ORIGINAL = {"pitch_ramp": (3.9, 10), "chevron_hurdle": (4.3, 13), "mixed": (4.4, 14)}


def scan_poses(world) -> list[tuple[float, float, float, float]]:
    """Sensor stops every 1.5 m along the course (x, y, yaw, ground z)."""
    xs = np.arange(0.0, world.goal[0] + 0.01, 1.5)
    return [(float(x), 0.0, 0.0, float(world.height(np.array([x]), np.array([0.0]))[0])) for x in xs]


def run_scenario(planner: Planner, name: str, runs: int, budget: float) -> dict:
    world = make_world(name)
    t0 = time.perf_counter()
    terrain = build_map_from_scans(world, scan_poses(world))
    map_time = time.perf_counter() - t0
    gx, gy, gyaw = world.goal
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), planner.params.get_float("foot/separation", 0.22))
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start, max_planning_time=budget)
    rows = []
    for _ in range(runs):
        res = planner.plan(req, terrain)
        if not res.ok:
            return {"error": f"{res.status.value}: {res.message}"}
        st = res.stats
        eps1 = [t for e, t in st["epsilon_times"] if e <= 1.0]
        rows.append({"time_to_first_s": st["time_to_first_solution"], "time_to_eps1_s": eps1[0] if eps1 else None,
                     "steps": len(res.plan.steps), "expansions": st["expansions"],
                     "successors_per_s": st["successors_evaluated"] / max(st["search_time"], 1e-9),
                     "cost": res.plan.cost, "final_epsilon": st["final_epsilon"]})
    out = {}
    for key in rows[0]:
        vals = [r[key] for r in rows if r[key] is not None]
        out[key] = statistics.median(vals) if vals else None
    out["steps"] = int(out["steps"])
    out["expansions"] = int(out["expansions"])
    out["map_build_s"] = map_time
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--parameter-set", default="default")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--budget", type=float, default=5.0, help="max planning time per request (s)")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. informed_heuristic/scale=0.9 (YAML value)")
    args = ap.parse_args(argv)
    params = parameter_sets()[args.parameter_set].copy()
    for item in args.param:
        key, _, value = item.partition("=")
        params.set(key, yaml.safe_load(value))
    planner = Planner()
    planner.load(params)
    results = {name: run_scenario(planner, name, args.runs, args.budget) for name in args.scenarios.split(",")}
    cmd = "python benchmarks/planning.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"# {cmd.strip()}  (parameter set {args.parameter_set!r}, median of {args.runs} runs, map from scans)")
    head = f"{'scenario':<15}{'first plan':>11}{'eps 1':>9}{'steps':>7}{'expans.':>9}{'succ/s':>10}{'cost':>8}" \
           f"{'original (Table I)':>22}"
    print(head)
    print("-" * len(head))
    for name, r in results.items():
        orig = ORIGINAL.get(name)
        o = f"{orig[0]:.1f} s / {orig[1]} steps" if orig else "-"
        if "error" in r:
            print(f"{name:<15}{r['error']}")
            continue
        e1 = f"{r['time_to_eps1_s'] * 1000:.0f} ms" if r["time_to_eps1_s"] is not None else "-"
        print(f"{name:<15}{r['time_to_first_s'] * 1000:>8.0f} ms{e1:>9}{r['steps']:>7}{r['expansions']:>9}"
              f"{r['successors_per_s']:>10.0f}{r['cost']:>8.3f}{o:>22}")
    if args.json:
        keys = ("time_to_first_s", "time_to_eps1_s", "steps", "expansions", "successors_per_s", "cost")
        print(json.dumps({"scenarios": {n: ({k: r[k] for k in keys} if "error" not in r else r)
                                        for n, r in results.items()}}))
    return 0 if all("error" not in r for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
