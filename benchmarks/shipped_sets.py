"""Every shipped parameter set on every scenario, on maps fused from simulated scans: plans, or the reason why not.

    python benchmarks/shipped_sets.py [--sets default,thormang3] [--scenarios flat,mixed] [--budget 10]
                                      [--first] [--origin-only] [--json]

Maps: the head sensor (lidar + depth camera) scans every 1.5 m along the course, as a robot that walked it
would have, or only from the start with --origin-only. The integrator guide's `my_robot` is added from
docs/integrator_guide.md. Start feet centred at the origin facing +x. With --json the last line is
{"sets": {SET: {SCENARIO: {ok, steps, time_s, time_to_first_s, final_epsilon, expansions, status, message}}}}.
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

from common.model.messages import Feet, Pose, StepPlanRequest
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


def run(name: str, params, terrain, world, budget: float, first: bool) -> dict:
    p = Planner()
    p.load(params)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params.get_float("foot/separation"))
    gx, gy, gyaw = world.goal
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, 0.0, 0.0, 0.0, gyaw), start=start,
                          mode="2d" if name == "atlas_2d" else "3d", max_planning_time=budget,
                          first_solution_only=first)
    t0 = time.perf_counter()
    res = p.plan(req, terrain)
    st = res.stats
    return {"ok": res.ok, "steps": len(res.plan.steps) if res.ok else None, "time_s": time.perf_counter() - t0,
            "time_to_first_s": st.get("time_to_first_solution"), "final_epsilon": st.get("final_epsilon"),
            "expansions": st.get("expansions"), "status": None if res.ok else res.status.name,
            "message": res.message}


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
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ["FOOTSTEP_CONFIG"] = str(config_with_guide_robot())
    sets = parameter_sets()
    names = [s for s in args.sets.split(",") if s]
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
            r = run(n, sets[n], terrain, world, args.budget, args.first)
            out[n][scenario] = r
            print(f"| {n} | {scenario} | {cell(r)} |", flush=True)
    if args.json:
        print(json.dumps({"sets": out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
