"""Swing trajectories against the ground truth: every planned swing swept with the sole's box through the world.

    python benchmarks/swing.py [--courses chevron_hurdle,stairs,stepping_stones,mixed] [--sets default,...]
                               [--runs 3] [--budget 5] [--quick]

Maps are fused from simulated scans (``benchmarks/planning.py``'s ``build_map``); each shipped robot plans every
course its limits allow (a plan on the course's ground-truth map within the budget), from feet at the origin.
Each step's swing path is walked every 1 cm of its length with the swinging sole's box (the robot's foot size,
turned evenly from the start yaw to the end yaw) and its bottom is compared with the exact top of the world's
solids under the box, sampled every 1 cm. The lift-off and the set-down are the path's first and last segments,
straight up from and down to the footholds, inside the sole's own column: they are left out of the figures.

Columns: steps, swing collisions (steps whose sole goes below the world anywhere in flight), the minimum
clearance in flight, the mean apex over flat ground (steps whose swept ground varies by under 1 cm and is all
known to the map, since unknown cells count as obstacles: the path's top above it), the time swing planning adds to a plan (the swing planner's; median, p95 and the median ratio to
the plan's own planning time in the same run) and the plan's
duration (``total_duration``, else the sum of the step durations). The last line is JSON:
{"courses": {NAME: {"steps", "swing_collisions", "min_clearance_m", "flat_apex_m", "added_ms": {"median", "p95"},
"added_ratio", "plan_duration_s", "robots": {SET: {...the same per robot}}}}}.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from benchmarks.planning import build_map
from benchmarks.stats import p50, p95
from common.model.geometry import wrap_angle
from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world
from services.planner.core.plugin_types import SwingPlanner
from services.planner.planner import Planner

COURSES = ("chevron_hurdle", "stairs", "stepping_stones", "mixed")
SETS = ("default", "thormang3", "small_humanoid")
SPACING = 0.01


def sole_points(foot: tuple[float, float], spacing: float = SPACING) -> np.ndarray:
    """(K, 2) points covering the sole's box in the foot frame, ``spacing`` apart, its edges included."""
    u = np.linspace(-foot[0] / 2, foot[0] / 2, int(np.ceil(foot[0] / spacing)) + 1)
    v = np.linspace(-foot[1] / 2, foot[1] / 2, int(np.ceil(foot[1] / spacing)) + 1)
    return np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)


def resample(path: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """Points every ``spacing`` along the 3D polyline ``path``, both ends included."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / spacing)) + 1))
    return np.column_stack([np.interp(s, arc, path[:, k]) for k in range(3)])


def sweep(world, terrain, path: list[list[float]], yaw0: float, yaw1: float, sole: np.ndarray) -> dict:
    """The swing's flight (its path but the first and last segments) swept with the sole against ``world``:
    the sole bottom's height above the solids under it per sample, the ground's range under the sweep and
    whether the map knows all of that ground."""
    pts = np.asarray(path, np.float64)
    flight = resample(pts[1:-1])
    a, b = pts[0, :2], pts[-1, :2]
    span = np.linalg.norm(b - a)
    frac = np.clip(np.linalg.norm(flight[:, :2] - a, axis=1) / span, 0.0, 1.0) if span > 1e-9 else \
        np.zeros(len(flight))
    yaw = yaw0 + wrap_angle(yaw1 - yaw0) * frac
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = flight[:, :1] + c * sole[:, 0] - s * sole[:, 1]
    y = flight[:, 1:2] + s * sole[:, 0] + c * sole[:, 1]
    ground = world.height(x, y)
    top = ground.max(axis=1)
    known = bool(terrain.known_at(np.column_stack([x.ravel(), y.ravel()])).all())
    return {"gap": flight[:, 2] - top, "ground_range": float(ground.max() - ground.min()),
            "apex": float(flight[:, 2].max() - ground.max()), "known": known}


def swing_figures(world, terrain, plan: StepPlan, foot: tuple[float, float]) -> list[dict]:
    """``sweep`` of every step of ``plan`` that carries a swing path."""
    sole = sole_points(foot)
    last = {"left": plan.start.left.pose, "right": plan.start.right.pose}
    out = []
    for step in plan.steps:
        before, after = last[step.foot.leg], step.foot.pose
        last[step.foot.leg] = after
        if len(step.swing_path) >= 3:
            out.append(sweep(world, terrain, step.swing_path, before.yaw, after.yaw, sole))
    return out


def walkable(planner: Planner, world, budget: float) -> str | None:
    """Why the loaded robot cannot walk ``world`` at all (no plan on its ground-truth map), or None."""
    req = request(planner, world, budget)
    req.first_solution_only = True
    res = planner.plan(req, build_map(world, "truth"))
    return None if res.ok else f"{res.status.value}: {res.message}"


def request(planner: Planner, world, budget: float) -> StepPlanRequest:
    gx, gy, gyaw = world.goal
    gz = float(world.height(np.array([gx]), np.array([gy]))[0])
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), planner.params.get_float("foot/separation", 0.22))
    return StepPlanRequest(goal=Pose.from_xyz_rpy(gx, gy, gz, 0.0, 0.0, gyaw), start=start, max_planning_time=budget)


def added_seconds(planner: Planner, stats: dict) -> float:
    """What swing planning took in one plan: the set's swing planner (the in-search limit is part of the search,
    whose time ``benchmarks/planning.py`` compares)."""
    swing = planner.manager.get_plugin(SwingPlanner)
    return float(stats.get("plugin_time", {}).get(swing.name, 0.0)) if swing is not None else 0.0


def run_one(planner: Planner, world, terrain, runs: int, budget: float) -> dict:
    foot = (planner.params.get_float("foot/size/x"), planner.params.get_float("foot/size/y"))
    added, ratio, sweeps, plan = [], [], [], None
    for _ in range(runs):
        res = planner.plan(request(planner, world, budget), terrain)
        if not res.ok:
            return {"error": f"{res.status.value}: {res.message}"}
        plan = res.plan
        added.append(added_seconds(planner, res.stats))
        ratio.append(added[-1] / max(res.stats["planning_time"], 1e-9))
    sweeps = swing_figures(world, terrain, plan, foot)
    gaps = np.concatenate([s["gap"] for s in sweeps]) if sweeps else np.zeros(0)
    flat = [s["apex"] for s in sweeps if s["ground_range"] < 0.01 and s["known"]]
    duration = plan.total_duration or sum(s.step_duration for s in plan.steps)
    return {"steps": len(plan.steps), "swing_collisions": sum(int((s["gap"] < 0).any()) for s in sweeps),
            "min_clearance_m": round(float(gaps.min()), 4) if gaps.size else None,
            "flat_apex_m": round(float(np.mean(flat)), 4) if flat else None,
            "added_ms": {"median": round(p50(added) * 1000, 2), "p95": round(p95(added) * 1000, 2)},
            "added_ratio": round(p50(ratio), 4), "plan_duration_s": round(float(duration), 3),
            "_added": added, "_ratio": ratio, "_flat": flat}


def combine(robots: dict[str, dict]) -> dict:
    """One course's figures over every robot that walked it."""
    ok = [r for r in robots.values() if "steps" in r]
    if not ok:
        return {"steps": 0, "robots": robots}
    added = [a for r in ok for a in r["_added"]]
    flat = [a for r in ok for a in r["_flat"]]
    clear = [r["min_clearance_m"] for r in ok if r["min_clearance_m"] is not None]
    out = {"steps": sum(r["steps"] for r in ok), "swing_collisions": sum(r["swing_collisions"] for r in ok),
           "min_clearance_m": min(clear) if clear else None,
           "flat_apex_m": round(float(np.mean(flat)), 4) if flat else None,
           "added_ms": {"median": round(p50(added) * 1000, 2), "p95": round(p95(added) * 1000, 2)},
           "added_ratio": round(p50([x for r in ok for x in r["_ratio"]]), 4),
           "plan_duration_s": round(sum(r["plan_duration_s"] for r in ok), 3)}
    for r in robots.values():
        for k in ("_added", "_ratio", "_flat"):
            r.pop(k, None)
    out["robots"] = robots
    return out


def fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--courses", default=",".join(COURSES))
    ap.add_argument("--sets", default=",".join(SETS), help="shipped parameter sets (robots)")
    ap.add_argument("--runs", type=int, default=3, help="plans per course and robot (the timing's samples)")
    ap.add_argument("--budget", type=float, default=5.0, help="max planning time per plan (s)")
    ap.add_argument("--quick", action="store_true", help="chevron_hurdle, the default robot, one run")
    args = ap.parse_args(argv)
    courses, sets, runs = args.courses.split(","), args.sets.split(","), args.runs
    if args.quick:
        courses, sets, runs = ["chevron_hurdle"], ["default"], 1
    worlds = {c: make_world(c) for c in courses}
    maps = {c: build_map(w, "scans") for c, w in worlds.items()}
    results: dict[str, dict[str, dict]] = {c: {} for c in courses}
    for name in sets:
        planner = Planner()
        planner.load(parameter_sets()[name])
        for c in courses:
            why = walkable(planner, worlds[c], args.budget)
            results[c][name] = {"walkable": False, "why": why} if why else \
                run_one(planner, worlds[c], maps[c], runs, args.budget)
    cmd = "python benchmarks/swing.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"# {cmd.strip()}  (maps fused from simulated scans, {runs} plan(s) per course and robot)")
    head = (f"{'course':<16}{'robot':<16}{'steps':>6}{'collisions':>11}{'min clear':>10}{'flat apex':>10}"
            f"{'added ms':>9}{'p95':>7}{'ratio':>7}{'duration':>9}")
    print(head)
    print("-" * len(head))
    out = {}
    for c in courses:
        for name, r in results[c].items():
            if "steps" not in r:
                print(f"{c:<16}{name:<16}{r.get('why') or r.get('error')}"[:len(head) + 40])
                continue
            print(f"{c:<16}{name:<16}{r['steps']:>6}{r['swing_collisions']:>11}{fmt(r['min_clearance_m'], '.3f'):>10}"
                  f"{fmt(r['flat_apex_m'], '.3f'):>10}{r['added_ms']['median']:>9.2f}{r['added_ms']['p95']:>7.2f}"
                  f"{100 * r['added_ratio']:>6.1f}%{r['plan_duration_s']:>8.2f}s")
        out[c] = combine(results[c])
    print(json.dumps({"courses": out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
