"""How much of the real cost-to-go the admissible heuristic covers, along a plan searched to epsilon = 1.

    python benchmarks/heuristic_gap.py [--scenarios sidestep_1m,turn_180,turn_90] [--budget 20] [--map truth]
                                       [--param KEY=VALUE ...] [--proof] [--json]

Per scenario: the plan's cost and whether it is proven optimal, then h / (cost still to pay) at the first
placed foot and averaged over the plan's feet, and the steps the bound counts against the steps left. A
share above 1 would be an overestimate (reported as ``violations``).

With --proof, a second table says where the epsilon = 1 proof spends its work: the gap (cost still to pay
less h) at the first placed foot split by term of the informed heuristic (steps, foot travel, turn), and how
many states the search closed with a slack C - (g + h) of at most 0.1, 0.3 and 0.5. The search must close
every state whose slack is positive, so a tighter bound removes exactly the states whose slack it takes. Each
term is measured against its own bound, so the three need not add up to the gap (the motion bound takes the
smaller of its two choices of closing foot, and a goal tolerance is free for one foot only).
With --json the last line is {"scenarios": {NAME: {cost, proven_optimal, share_first, share_mean, violations,
h_first, rest_first[, gap_steps, gap_travel, gap_turn, closed, slack_le_0.1, slack_le_0.3, slack_le_0.5]}}}.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from unittest import mock

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from common.model.geometry import wrap_angle
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.worlds import make_world
from services.planner.placement.store import foot_pose
from services.planner.planner import Planner
from services.planner.plugins.informed_heuristic import InformedHeuristic
from services.planner.search.ara_star import ARAStar

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planning import build_map, with_overrides


def _kept_search(held: list):
    """Patches ``ARAStar.run`` (the compiled search's too) to keep the search object (its g, h and closed arrays)
    in ``held``."""
    original = ARAStar.run

    def run(self, *args, **kwargs):
        held.append(self)
        return original(self, *args, **kwargs)
    return mock.patch.object(ARAStar, "run", run)


def proof_slack(search: ARAStar, cost: float) -> dict:
    """How many states the search closed, and how many of them with slack cost - (g + h) at most 0.1/0.3/0.5."""
    n = search.goal
    closed = np.asarray(search.closed[:n])
    idx = np.flatnonzero(closed > 0)
    g = np.asarray(search.g1[:n])[idx] - 1.0  # g1 holds g + 1 (0: never reached)
    slack = cost - (g + np.asarray(search.h[:n])[idx])
    out = {"closed": int(idx.size)}
    for q in (0.1, 0.3, 0.5):
        out[f"slack_le_{q}"] = int((slack <= q).sum())
    return out


def gap_by_term(env, feet: list, i: int) -> dict:
    """Cost still to pay less the informed heuristic's bound, per term, for the plan's foot ``i`` (NaN without
    an informed heuristic in the set)."""
    plug = next((p for p in env.p.heuristics if isinstance(p, InformedHeuristic)), None)
    if plug is None:
        return {"gap_steps": math.nan, "gap_travel": math.nan, "gap_turn": math.nan}
    b = plug.bound
    f, s = feet[i], feet[i - 1]
    a = lambda v: np.array([v])
    o = 1 - f.leg
    d_f, t_f = float(plug.travel(f.leg, a(f.x), a(f.y))[0]), float(plug.turn(f.leg, a(f.yaw))[0])
    d_s, t_s = float(plug.travel(o, a(s.x), a(s.y))[0]), float(plug.turn(o, a(s.yaw))[0])
    n = float(plug.steps(f.leg, a(f.x), a(f.y), a(f.yaw), s.x, s.y, s.yaw, a(d_f), a(t_f), d_s, t_s)[0])
    travel = turn = 0.0
    last = {feet[k].leg: feet[k] for k in range(i + 1)}
    for j in range(i + 1, len(feet)):
        prev = last[feet[j].leg]
        travel += math.hypot(feet[j].x - prev.x, feet[j].y - prev.y)
        turn += abs(float(wrap_angle(feet[j].yaw - prev.yaw)))
        last[feet[j].leg] = feet[j]
    return {"gap_steps": b.per_step * (len(feet) - 1 - i - n), "gap_travel": b.per_metre * (travel - d_f - d_s),
            "gap_turn": b.per_radian * (turn - t_f - t_s)}


def gap(planner: Planner, name: str, budget: float, source: str, proof: bool = False) -> dict:
    world = make_world(name)
    terrain = build_map(world, source)
    gx, gy, gyaw = world.goal
    gz = float(world.height(np.array([gx]), np.array([gy]))[0])
    sep = planner.params.get_float("foot/separation", 0.22)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), sep)
    goal = Pose.from_xyz_rpy(gx, gy, gz, 0.0, 0.0, gyaw)
    held: list = []
    with _kept_search(held):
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
    out = {"cost": res.plan.cost, "proven_optimal": bool(res.stats.get("proven_optimal")),
           "share_first": shares[0], "share_mean": float(np.mean(shares)),
           "violations": int(sum(h > r + 1e-9 for h, r in zip(hs, rests))), "h_first": hs[0],
           "rest_first": rests[0]}
    if proof and held:
        out.update(gap_by_term(env, feet, 1))
        out.update(proof_slack(held[-1], res.plan.cost))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="sidestep_1m,turn_180,turn_90,stairs,mixed")
    ap.add_argument("--budget", type=float, default=20.0)
    ap.add_argument("--map", choices=("scans", "truth"), default="truth")
    ap.add_argument("--parameter-set", default="default")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. informed_heuristic/table/lattice_radius=5 (YAML value)")
    ap.add_argument("--proof", action="store_true", help="split the gap by term and count the proof's states by slack")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    planner = Planner()
    planner.load(with_overrides(parameter_sets()[args.parameter_set], args.param))
    out = {}
    print(f"# python benchmarks/heuristic_gap.py --scenarios {args.scenarios} --budget {args.budget:g} "
          f"--map {args.map}" + "".join(f" --param {p}" for p in args.param) + (" --proof" if args.proof else ""))
    print(f"{'scenario':16s} {'cost':>7s} {'optimal':>8s} {'h first':>8s} {'rest':>7s} {'share':>6s} "
          f"{'mean':>6s} {'over':>5s}")
    for name in args.scenarios.split(","):
        r = gap(planner, name, args.budget, args.map, args.proof)
        out[name] = r
        if "error" in r:
            print(f"{name:16s} {r['error']}")
            continue
        print(f"{name:16s} {r['cost']:7.3f} {'yes' if r['proven_optimal'] else 'no':>8s} {r['h_first']:8.3f} "
              f"{r['rest_first']:7.3f} {r['share_first']:6.3f} {r['share_mean']:6.3f} {r['violations']:5d}")
    if args.proof:
        print()
        print(f"{'scenario':16s} {'gap':>6s} {'steps':>6s} {'travel':>6s} {'turn':>6s} {'closed':>8s} "
              f"{'<=0.1':>7s} {'<=0.3':>7s} {'<=0.5':>7s}")
        for name, r in out.items():
            if "closed" not in r:
                continue
            print(f"{name:16s} {r['rest_first'] - r['h_first']:6.3f} {r['gap_steps']:6.3f} {r['gap_travel']:6.3f} "
                  f"{r['gap_turn']:6.3f} {r['closed']:8d} {r['slack_le_0.1']:7d} {r['slack_le_0.3']:7d} "
                  f"{r['slack_le_0.5']:7d}")
    if args.json:
        print(json.dumps({"scenarios": out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
