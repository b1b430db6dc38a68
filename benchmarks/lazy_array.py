"""Scattered first touches of region-sized arrays, with numpy's huge pages and with ``lazy_zeros``; and the
first far-goal plan (2D, 25M-state region) of a fresh planner with each.

    python benchmarks/lazy_array.py [--json]

Each variant runs in its own process (a fresh heap, as a restarted planner has). With --json the last line is
{"touch_s": {"numpy": S, "lazy": S}, "far_plan_expansions": {"numpy": N, "lazy": N}}.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[2])
from services.planner.core import lazy_array
from services.planner.placement import store as placement
from services.planner.search import ara_star as search
if sys.argv[1] == "numpy":
    search.lazy_zeros = placement.lazy_zeros = np.zeros
zeros = np.zeros if sys.argv[1] == "numpy" else lazy_array.lazy_zeros
n = 25_000_000
arrs = [zeros(n, np.float64) for _ in range(3)] + [zeros(n, np.int32) for _ in range(3)]
idx = np.random.default_rng(0).integers(0, n, 20_000)
t = time.perf_counter()
for a in arrs:
    a[idx] = 1
touch = time.perf_counter() - t
del arrs
from common.pluginlib.config import parameter_sets
from common.model.messages import Feet, Pose, StepPlanRequest
from services.planner.planner import Planner
p = Planner(); p.load(parameter_sets()["default"])
start = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)
p.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(1.0, 0, 0), start=start, mode="2d", max_planning_time=1.0), None)
res = p.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(15.0, 8.0, 0.0, yaw=2.0), start=start, mode="2d",
                             max_planning_time=1.5), None)
print(json.dumps({"touch_s": touch, "expansions": res.stats["expansions"], "ok": res.ok}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = {}
    for variant in ("numpy", "lazy"):
        r = subprocess.run([sys.executable, "-c", CHILD, variant, str(ROOT)], capture_output=True, text=True,
                           check=True, timeout=300)
        out[variant] = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"{'variant':8} {'20k scattered writes x6 arrays (s)':>36} {'far plan expansions in 1.5 s':>30} {'ok':>4}")
    for v, o in out.items():
        print(f"{v:8} {o['touch_s']:36.3f} {o['expansions']:30d} {o['ok']!s:>4}")
    print("reproduce: python benchmarks/lazy_array.py --json")
    if args.json:
        print(json.dumps({"touch_s": {v: o["touch_s"] for v, o in out.items()},
                          "far_plan_expansions": {v: o["expansions"] for v, o in out.items()}}))


if __name__ == "__main__":
    main()
