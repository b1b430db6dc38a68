"""Footstep planning benchmark, terrain fused from simulated scans, robot atlas, start feet at the origin facing +x.

    python benchmarks/planning.py [--suite table1|hard] [--runs 5] [--json] [--parameter-set default]
                                  [--scenarios flat,mixed] [--budget S] [--param informed_heuristic/scale=0.9]
                                  [--max-expansions N]  (a fixed amount of search: compare expansions_per_s)

``--suite table1`` (the default) runs the DRC-like courses beside the original framework's Table I (Stumpf et
al. 2014); ``--suite hard`` runs turns, sidesteps, a diagonal, an L corridor, stairs, stepping stones and 30 m
of flat ground. With --json the last line is {"scenarios": {NAME: {time_to_first_s, time_to_eps1_s, steps,
cost, first_cost, expansions, expansions_per_s, successors_per_s, proven_optimal, optimal_in_search}}}.
The 'optimal' column: 'proof' (proven_optimal), 'search' (epsilon 1 over the search's one-foot states, which
keep only their cheapest way in: the stock step costs read the foot before, so this is a bound, not a proof), 'no'.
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
import yaml

from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import HARD, TABLE_I, make_world, rasterize
from services.planner.planner import Planner
from services.terrain.build import build_map_from_scans

SUITES = {"table1": TABLE_I, "hard": HARD}
ORIGINAL = {"pitch_ramp": (3.9, 10), "chevron_hurdle": (4.3, 13), "mixed": (4.4, 14)}


def scan_poses(world) -> list[tuple[float, float, float, float]]:
    """Sensor stops every 1.5 m along the course (x, y, yaw, ground z); Table I courses as they were always scanned."""
    if world.name not in TABLE_I:
        return world.scan_stops(1.5)
    xs = np.arange(0.0, world.goal[0] + 0.01, 1.5)
    return [(float(x), 0.0, 0.0, float(world.height(np.array([x]), np.array([0.0]))[0])) for x in xs]


def with_overrides(params, items: list[str]):
    """A copy of ``params`` with each ``KEY=VALUE`` of ``items`` set (the value read as YAML)."""
    out = params.copy()
    for item in items:
        key, _, value = item.partition("=")
        out.set(key, yaml.safe_load(value))
    return out


def build_map(world, source: str):
    """The course's map: fused from simulated scans, or the exact ground truth (``--map truth``)."""
    if source == "truth":
        gx, gy = world.goal[:2]
        return rasterize(world, 0.02, (min(0.0, gx) - 2.0, max(0.0, gx) + 4.0), (min(0.0, gy) - 3.0, max(0.0, gy) + 3.0))
    return build_map_from_scans(world, scan_poses(world))


def run_scenario(planner: Planner, name: str, runs: int, budget: float, source: str = "scans",
                 max_expansions: int = 0) -> dict:
    world = make_world(name)
    t0 = time.perf_counter()
    terrain = build_map(world, source)
    map_time = time.perf_counter() - t0
    gx, gy, gyaw = world.goal
    gz = float(world.height(np.array([gx]), np.array([gy]))[0])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), planner.params.get_float("foot/separation", 0.22))
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, gz, 0.0, 0.0, gyaw), start=start, max_planning_time=budget,
                          max_expansions=max_expansions)
    rows = []
    for _ in range(runs):
        costs: list[float] = []
        res = planner.plan(req, terrain, on_solution=lambda plan, info: costs.append(info["cost"]))  # noqa: B023 (called in this iteration)
        if not res.ok and not (max_expansions and res.stats.get("search_status") == "expansions"):
            return {"error": f"{res.status.value}: {res.message}"}
        st = res.stats
        eps1 = [t for e, t in st["epsilon_times"] if e <= 1.0]
        rows.append({"time_to_first_s": st["time_to_first_solution"], "time_to_eps1_s": eps1[0] if eps1 else None,
                     "steps": len(res.plan.steps) if res.plan else 0, "cost": res.plan.cost if res.plan else None,
                     "first_cost": costs[0] if costs else (res.plan.cost if res.plan else None),
                     "expansions": st["expansions"],
                     "expansions_per_s": st["expansions"] / max(st["search_time"], 1e-9),
                     "successors_per_s": st["successors_evaluated"] / max(st["search_time"], 1e-9),
                     "final_epsilon": st["final_epsilon"],
                     "proven_optimal": bool(st.get("proven_optimal", False)),
                     "optimal_in_search": bool(st.get("optimal_in_search", False)),
                     "eps1_runs": 1 if eps1 else 0})
    out = {}
    for key in rows[0]:
        vals = [r[key] for r in rows if r[key] is not None]
        out[key] = statistics.median(vals) if vals and key != "eps1_runs" else None
    out["eps1_runs"] = sum(r["eps1_runs"] for r in rows)
    out["proven_optimal"] = all(r["proven_optimal"] for r in rows)
    out["optimal_in_search"] = all(r["optimal_in_search"] for r in rows)
    out["steps"] = int(out["steps"])
    out["expansions"] = int(out["expansions"])
    out["map_build_s"] = map_time
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--parameter-set", default="default")
    ap.add_argument("--suite", default="table1", choices=sorted(SUITES))
    ap.add_argument("--scenarios", default=None, help="comma-separated names (default: the suite's)")
    ap.add_argument("--max-expansions", type=int, default=0, help="stop each request after N expansions (0: no limit)")
    ap.add_argument("--budget", type=float, default=None, help="max planning time per request (s; default 5, hard 10)")
    ap.add_argument("--map", default="scans", choices=("scans", "truth"), help="map from simulated scans or ground truth")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. informed_heuristic/scale=0.9 (YAML value)")
    args = ap.parse_args(argv)
    planner = Planner()
    planner.load(with_overrides(parameter_sets()[args.parameter_set], args.param))
    names = args.scenarios.split(",") if args.scenarios else list(SUITES[args.suite])
    budget = args.budget if args.budget is not None else (10.0 if args.suite == "hard" else 5.0)
    results = {name: run_scenario(planner, name, args.runs, budget, args.map, args.max_expansions) for name in names}
    cmd = "python benchmarks/planning.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"# {cmd.strip()}  (parameter set {args.parameter_set!r}, median of {args.runs} runs, map from {args.map})")
    head = f"{'scenario':<16}{'first plan':>11}{'eps 1':>10}{'steps':>7}{'expans.':>9}{'exp/s':>8}{'cost':>8}" \
           f"{'1st cost':>9}{'optimal':>8}{'original (Table I)':>22}"
    print(head)
    print("-" * len(head))
    for name, r in results.items():
        orig = ORIGINAL.get(name)
        o = f"{orig[0]:.1f} s / {orig[1]} steps" if orig else "-"
        if "error" in r:
            print(f"{name:<16}{r['error']}")
            continue
        e1 = f"{r['time_to_eps1_s'] * 1000:.0f} ms" if r["time_to_eps1_s"] is not None else \
            f"e={r['final_epsilon']:.2f}"
        print(f"{name:<16}{r['time_to_first_s'] * 1000:>8.0f} ms{e1:>10}{r['steps']:>7}{r['expansions']:>9}"
              f"{r['expansions_per_s']:>8.0f}{r['cost']:>8.3f}{r['first_cost']:>9.3f}"
              f"{'proof' if r['proven_optimal'] else 'search' if r['optimal_in_search'] else 'no':>8}{o:>22}")
    if args.json:
        keys = ("time_to_first_s", "time_to_eps1_s", "steps", "cost", "first_cost", "expansions", "expansions_per_s",
                "successors_per_s", "proven_optimal", "optimal_in_search")
        print(json.dumps({"scenarios": {n: ({k: r[k] for k in keys} if "error" not in r else r)
                                        for n, r in results.items()}}))
    return 0 if all("error" not in r for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
