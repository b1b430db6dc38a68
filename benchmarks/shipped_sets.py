"""Every shipped parameter set on every scenario, on maps fused from simulated scans: plans, or the reason why not.

    python benchmarks/shipped_sets.py [--sets default,thormang3] [--scenarios flat,mixed] [--budget 10]
                                      [--first] [--origin-only] [--replans [--every 1.0]] [--json]

Maps: the head sensor (lidar + depth camera) scans every 1.5 m along the course, as a robot that walked it
would have, or only from the start with --origin-only. The integrator guide's `my_robot` is added from
docs/integrator_guide.md. Start feet centred at the origin facing +x. With --json the last line is
{"sets": {SET: {SCENARIO: {ok, steps, time_s, time_to_first_s, final_epsilon, expansions, status, message}}}}.

With --replans each set that plans a scenario (its limits allow it) then replans along its plan as the walking
robot does: every ``--every`` metres the plan's feet walked, a first-solution request (1 s budget) from the demo's
stitching point (the step after the next, with the foot before it) to the goal, to the same Planner (which keeps
what earlier requests built, as the service does). A second table gives, per set and scenario, the first plan's
time to its first solution and the replans' median and p95, each beside the default set's on the same scenario
in the same run as a ratio (the default set is added when not asked for), and a third where the replans' time goes
(``profile_table``: expansions, search ms per expansion, shares of search and preparation, successors per
expansion, placements reused; each replan's figures are in the JSON's replans rows); the JSON then also has
{"speed": {SET: {SCENARIO: {first_ms, replans, replan_ms: {median, p95}, expansions: {median, p95}, ratio:
{first, median, p95}}}}}.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np
import yaml

from benchmarks.stats import p50, p95
from common.model.messages import Feet, Pose, StepPlanRequest, other_leg
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world
from services.planner.planner import Planner
from services.terrain.build import build_map_from_scans

SETS = ("default", "rtr", "atlas_2d", "thormang3", "small_humanoid", "my_robot")
SCENARIOS = ("flat", "pitch_ramp", "chevron_hurdle", "mixed")


def config_with_guide_robot() -> Path:
    """A copy of config/ with the integrator guide's my_robot parameter and plugin sets added."""
    root = Path(tempfile.mkdtemp(prefix="footstep_sets_")) / "config"
    shutil.copytree(ROOT / "config", root)
    for block in re.findall(r"```yaml\n(.*?)```", (ROOT / "docs" / "integrator_guide.md").read_text(), re.S):
        doc = yaml.safe_load(block) or {}
        folder = "params" if "parameter_sets" in doc else "plugin_sets" if "plugin_sets" in doc else None
        if folder:
            (root / folder / "my_robot.yaml").write_text(block)
    return root


def scan_poses(world, origin_only: bool) -> list[tuple[float, float, float, float]]:
    xs = [0.0] if origin_only else np.arange(0.0, world.goal[0] + 0.01, 1.5)
    return [(float(x), 0.0, 0.0, float(world.height(np.array([x]), np.array([0.0]))[0])) for x in xs]


def run(name: str, params, terrain, world, budget: float, first: bool, replan_every: float = 0.0) -> dict:
    """One plan from the start feet to the scenario's goal; with ``replan_every`` > 0 also the replans along it
    (``replans_along``)."""
    p = Planner()
    p.load(params)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params.get_float("foot/separation"))
    gx, gy, gyaw = world.goal
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start,
                          mode="2d" if name == "atlas_2d" else "3d", max_planning_time=budget,
                          first_solution_only=first)
    t0 = time.perf_counter()
    res = p.plan(req, terrain)
    elapsed = time.perf_counter() - t0
    st = res.stats
    out = {"ok": res.ok, "steps": len(res.plan.steps) if res.ok else None, "time_s": elapsed,
           "time_to_first_s": st.get("time_to_first_solution"), "final_epsilon": st.get("final_epsilon"),
           "expansions": st.get("expansions"), "status": None if res.ok else res.status.name,
           "message": res.message}
    if replan_every > 0 and res.ok:
        out["replans"] = replans_along(p, res.plan, req, terrain, replan_every)
    return out


def replans_along(planner: Planner, plan, req: StepPlanRequest, terrain, every: float) -> list[dict]:
    """(ms, expansions, ok) of the first-solution replans a robot walking ``plan`` asks for every ``every`` metres:
    from the stance at the demo's stitching point (the step after the next one, with the foot before it) to the
    request's goal, on the same map."""
    steps, out, walked = list(plan.steps), [], 0.0
    for i in range(1, len(steps) - 3):
        walked += float(np.linalg.norm(steps[i].foot.pose.position[:2] - steps[i - 1].foot.pose.position[:2])) / 2
        if walked < every:
            continue
        walked = 0.0
        pivot, before = steps[i + 1], steps[i]
        stance = Feet(pivot.foot, before.foot) if pivot.foot.leg == "left" else Feet(before.foot, pivot.foot)
        rq = StepPlanRequest(goal=req.goal, start=stance, start_foot=other_leg(pivot.foot.leg), mode=req.mode,
                             max_planning_time=1.0, first_solution_only=True)
        t0 = time.perf_counter()
        res = planner.plan(rq, terrain)
        out.append({"ms": 1000.0 * (time.perf_counter() - t0), "expansions": res.stats.get("expansions"),
                    "ok": res.ok, "steps": len(res.plan.steps) if res.ok else None, **where_time_goes(res.stats)})
    return out


def where_time_goes(st: dict) -> dict:
    """A replan's search and preparation ms, the guide's and heuristic's preparation ms (``informed_heuristic``
    holds both), successors per expansion and placements computed and reused, from its stats."""
    plugin = st.get("plugin_time") or {}
    return {"search_ms": 1000.0 * st.get("search_time", 0.0), "prep_ms": 1000.0 * st.get("preparation_time", 0.0),
            "heuristic_prep_ms": 1000.0 * plugin.get("informed_heuristic", 0.0),
            "successors": st.get("successors_evaluated"), "placed": st.get("placements_computed"),
            "reused": st.get("placements_reused")}


def profile_table(out: dict[str, dict[str, dict]]) -> str:
    """Per set and scenario, the replans' medians: expansions, search ms per expansion, the search's, the
    preparation's and the heuristic's preparation share of the replan, successors per expansion, placements reused."""
    lines = ["| set | scenario | expansions | search ms / expansion | search % | preparation % | heuristic prep % | "
             "successors / expansion | placements reused % |", "|---|---|---|---|---|---|---|---|---|"]

    def med(rows: list[dict], f) -> float | None:
        vals = [f(r) for r in rows if r.get("expansions")]
        return p50(vals) if vals else None

    def num(v: float | None, spec: str) -> str:
        return "-" if v is None else format(v, spec)
    for name, by_scenario in out.items():
        for scenario, r in by_scenario.items():
            rows = [x for x in r.get("replans", []) if x["ok"] and "search_ms" in x]
            if not rows:
                continue
            lines.append("| " + " | ".join([
                name, scenario, num(med(rows, lambda x: x["expansions"]), ".0f"),
                num(med(rows, lambda x: x["search_ms"] / x["expansions"]), ".3f"),
                num(med(rows, lambda x: 100.0 * x["search_ms"] / x["ms"]), ".0f"),
                num(med(rows, lambda x: 100.0 * x["prep_ms"] / x["ms"]), ".0f"),
                num(med(rows, lambda x: 100.0 * x["heuristic_prep_ms"] / x["ms"]), ".0f"),
                num(med(rows, lambda x: x["successors"] / x["expansions"]), ".0f"),
                num(med(rows, lambda x: 100.0 * x["reused"] / max(x["placed"] + x["reused"], 1)), ".0f")]) + " |")
    return "\n".join(lines)


def speed_rows(out: dict[str, dict[str, dict]]) -> dict[str, dict[str, dict]]:
    """Per set and scenario: the first plan's time to its first solution and the replans' median and p95 (ms), and
    their ratios to the default set's on the same scenario (None where either has no figure)."""
    def figures(r: dict) -> dict:
        ms = [x["ms"] for x in r.get("replans", [])]
        exp = [x["expansions"] for x in r.get("replans", []) if x["expansions"] is not None]
        first = r.get("time_to_first_s")
        return {"first_ms": None if first is None else 1000.0 * first, "replans": len(ms),
                "failed": sum(1 for x in r.get("replans", []) if not x["ok"]),
                "replan_ms": {"median": p50(ms), "p95": p95(ms)}, "expansions": {"median": p50(exp), "p95": p95(exp)}}

    def ratio(a: float | None, b: float | None) -> float | None:
        return None if a is None or not b else a / b
    rows: dict[str, dict[str, dict]] = {}
    for name, by_scenario in out.items():
        for scenario, r in by_scenario.items():
            if not r["ok"]:
                continue
            f = figures(r)
            base = out.get("default", {}).get(scenario)
            d = figures(base) if base is not None and base["ok"] else None
            f["ratio"] = {"first": ratio(f["first_ms"], d and d["first_ms"]),
                          "median": ratio(f["replan_ms"]["median"], d and d["replan_ms"]["median"]),
                          "p95": ratio(f["replan_ms"]["p95"], d and d["replan_ms"]["p95"])}
            rows.setdefault(name, {})[scenario] = f
    return rows


def speed_table(rows: dict[str, dict[str, dict]]) -> str:
    """The speed figures as a markdown table."""
    def num(v: float | None, spec: str) -> str:
        return "-" if v is None else format(v, spec)
    lines = ["| set | scenario | first ms | x default | replans (failed) | median ms | p95 ms | x default median | "
             "x default p95 | expansions median |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, by_scenario in rows.items():
        for scenario, f in by_scenario.items():
            r, ms = f["ratio"], f["replan_ms"]
            lines.append(f"| {name} | {scenario} | {num(f['first_ms'], '.0f')} | {num(r['first'], '.2f')} | "
                         f"{f['replans']} ({f['failed']}) | {num(ms['median'], '.1f')} | {num(ms['p95'], '.1f')} | "
                         f"{num(r['median'], '.2f')} | {num(r['p95'], '.2f')} | "
                         f"{num(f['expansions']['median'], '.0f')} |")
    return "\n".join(lines)


def cell(r: dict) -> str:
    if r["ok"]:
        return (f"{r['steps']} steps, first {r['time_to_first_s']:.2f} s, eps {r['final_epsilon']:.2f} "
                f"at {r['time_s']:.2f} s")
    return f"{r['status']}: {r['message']}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--budget", type=float, default=10.0, help="planning time per plan (s)")
    ap.add_argument("--first", action="store_true", help="stop at the first solution")
    ap.add_argument("--origin-only", action="store_true", help="scan only from the start, not along the course")
    ap.add_argument("--replans", action="store_true",
                    help="also replan along each plan and compare with the default set (see above)")
    ap.add_argument("--every", type=float, default=1.0, help="metres walked between replans (--replans)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ["FOOTSTEP_CONFIG"] = str(config_with_guide_robot())
    sets = parameter_sets()
    names = [s for s in args.sets.split(",") if s]
    if args.replans and "default" not in names:
        names.insert(0, "default")  # the ratios' reference, measured in the same run
    unknown = [n for n in names if n not in sets]
    if unknown:
        ap.error(f"unknown parameter sets {unknown} (known: {', '.join(sorted(sets))})")
    out: dict[str, dict[str, dict]] = {n: {} for n in names}
    print(f"command: python benchmarks/shipped_sets.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print("| set | scenario | result |\n|---|---|---|")
    for scenario in [s for s in args.scenarios.split(",") if s]:
        world = make_world(scenario)
        terrain = build_map_from_scans(world, scan_poses(world, args.origin_only))
        for n in names:
            r = run(n, sets[n], terrain, world, args.budget, args.first, args.every if args.replans else 0.0)
            out[n][scenario] = r
            print(f"| {n} | {scenario} | {cell(r)} |", flush=True)
    speed = speed_rows(out) if args.replans else None
    if speed is not None:
        print()
        print(speed_table(speed))
        print()
        print(profile_table(out))
    if args.json:
        print(json.dumps({"sets": out, **({"speed": speed} if speed is not None else {})}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
