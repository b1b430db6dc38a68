"""The body path (``planner/body_path``) over a robot-sized map window: 12 x 12 m at 2 cm (600 x 600 cells).

    python benchmarks/body_path.py [--runs 30] [--service]

Each scenario is a ground-truth map of a world over the window x [-2, 10], y [-6, 6]; the start is the origin.
Its body path is found ``--runs`` times by the default parameter set's body path planner (the reply of the query,
built in-process: the traversability layer, the A* and the straightening, every time from scratch). Beside it, in
the same run, one plain footstep plan (first solution, 3 m on the flat map) is timed as the baseline, so the ratio
of the two does not depend on the machine. ``--service`` also starts a router, the terrain service (with the pen
map) and the planner, and times the pen's NO_PATH answer through Zenoh, round trip. The last line is JSON:
{"body_path_ms": {"median", "p95"}, "scenarios": {name: {"status", "reason_code", "median_ms", "p95_ms",
"length_m", "known_fraction"}}, "plan_ms": median, "p95_over_plan": ratio, "service_round_trip_ms": {"median",
"p95"} or null}.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.stats import percentile_ms
from common.model.messages import Feet, Pose, StepPlanRequest
from common.pluginlib.config import parameter_sets
from common.sim.solids import box
from common.sim.worlds import World, ground, make_world, rasterize
from services.planner import route
from services.planner.planner import Planner

WINDOW = ((-2.0, 10.0), (-6.0, 6.0))


def _walled() -> World:
    """Two staggered 1 m walls across the way, 6 m wide each: the path winds round both."""
    return World([ground(), box((3.0, 1.0, 0.5), (0.1, 8.0, 1.0)), box((6.0, -1.0, 0.5), (0.1, 8.0, 1.0))], "walled")


#: name -> (world, goal x, y)
SCENARIOS = {
    "flat, goal 20 m off the map": (lambda: make_world("flat"), (20.0, 0.0)),
    "two staggered walls": (_walled, (9.0, 0.0)),
    "l_corridor": (lambda: make_world("l_corridor"), (3.1, -3.0)),
    "mixed course": (lambda: make_world("mixed"), make_world("mixed").goal[:2]),
    "pen_goal (walled off)": (lambda: make_world("pen_goal"), (3.0, 0.0)),
}


def _query(start: tuple[float, float], goal: tuple[float, float]) -> dict:
    return {"start": Pose.from_xyz_rpy(*start, 0.0).to_dict(), "goal": Pose.from_xyz_rpy(*goal, 0.0).to_dict()}


def library(planner: Planner, runs: int) -> dict[str, dict]:
    """Per scenario: the reply of the last run and the seconds of every run."""
    out = {}
    for name, (make, goal) in SCENARIOS.items():
        terrain = rasterize(make(), 0.02, *WINDOW)
        terrain.rolling = True  # the live map follows the robot: ground past its window may be walked
        req = _query((0.0, 0.0), goal)
        route.body_path_reply(req, planner, terrain, None)  # kernels loaded
        times, reply = [], None
        for _ in range(runs):
            t0 = time.perf_counter()
            reply = route.body_path_reply(req, planner, terrain, None)
            times.append(time.perf_counter() - t0)
        out[name] = {"reply": reply, "times": times}
    return out


def baseline(planner: Planner, runs: int) -> list[float]:
    """Seconds of a plain first-solution footstep plan, 3 m over the flat window."""
    terrain = rasterize(make_world("flat"), 0.02, *WINDOW)
    start = Feet.from_pose(Pose(), 0.22)
    req = StepPlanRequest(goal=Pose.from_xyz_rpy(3.0, 0.0, 0.0), start=start, first_solution_only=True,
                          max_planning_time=5.0)
    planner.plan(req, terrain)
    times = []
    for _ in range(max(5, runs // 3)):
        t0 = time.perf_counter()
        res = planner.plan(req, terrain)
        times.append(time.perf_counter() - t0)
        assert res.ok, res.message
    return times


def service(runs: int) -> list[float]:
    """Round-trip seconds of the pen's body path query through a router, the terrain service and the planner."""
    from common.runtime.client import FootstepClient
    from services.terrain.map_store import save_map
    from tests.procs import Router, spawn, stop_stack, wait_alive
    state = Path(tempfile.mkdtemp(prefix="body-path-bench-"))
    save_map(rasterize(make_world("pen_goal"), 0.02, (-4.0, 12.0), (-6.0, 6.0)), state / "map.fmap")
    router = Router()
    ns = "bpbench"
    procs = [spawn(["-m", "services.terrain", "--connect", router.endpoint, "--namespace", ns, "--state-dir",
                    str(state)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", ns],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    session = router.session()
    try:
        wait_alive(session, f"{ns}/alive/terrain", timeout=300)
        wait_alive(session, f"{ns}/alive/planner", timeout=300)
        client = FootstepClient(session, ns)
        while client.request("planner/status")["terrain_version"] <= 0:
            time.sleep(0.2)
        req = _query((0.0, 0.0), (3.0, 0.0))
        client.request("planner/body_path", req)
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            reply = client.request("planner/body_path", req)
            times.append(time.perf_counter() - t0)
            assert reply["reason_code"] == "ENCLOSED", reply
        return times
    finally:
        stop_stack(session, procs, router)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--service", action="store_true", help="also time the pen's answer through the services")
    args = ap.parse_args()
    planner = Planner()
    planner.load(parameter_sets()["default"])
    rows = library(planner, args.runs)
    plan_times = baseline(planner, args.runs)
    trip = service(args.runs) if args.service else []
    cmd = "python benchmarks/body_path.py " + " ".join(sys.argv[1:])
    print(f"# {cmd.strip()}  (default set, window x {WINDOW[0]} y {WINDOW[1]} at 2 cm, {args.runs} runs each)")
    print(f"{'scenario':<30}{'status':<9}{'reason':<10}{'length':>8}{'known':>7}{'median':>10}{'p95':>10}")
    everything, scenarios = [], {}
    for name, row in rows.items():
        r, t = row["reply"], row["times"]
        everything += t
        med, hi = percentile_ms(t, 50), percentile_ms(t, 95)
        scenarios[name] = {"status": r["status"], "reason_code": r["reason_code"], "median_ms": med, "p95_ms": hi,
                           "length_m": r["length_m"], "known_fraction": r["known_fraction"]}
        print(f"{name:<30}{r['status']:<9}{r['reason_code'] or '-':<10}{r['length_m']:>7.2f}m"
              f"{r['known_fraction']:>7.2f}{med:>8.2f}ms{hi:>8.2f}ms")
    total = (percentile_ms(everything, 50), percentile_ms(everything, 95))
    plan_ms = percentile_ms(plan_times, 50)
    print(f"{'all body paths':<57}{total[0]:>8.2f}ms{total[1]:>8.2f}ms")
    print(f"{'baseline: one 3 m footstep plan':<57}{plan_ms:>8.2f}ms{percentile_ms(plan_times, 95):>8.2f}ms")
    if trip:
        print(f"{'pen NO_PATH through the services':<57}{percentile_ms(trip, 50):>8.2f}ms"
              f"{percentile_ms(trip, 95):>8.2f}ms")
    print(json.dumps({"body_path_ms": {"median": total[0], "p95": total[1]}, "scenarios": scenarios,
                      "plan_ms": plan_ms, "p95_over_plan": round(total[1] / plan_ms, 3) if plan_ms else None,
                      "service_round_trip_ms": {"median": percentile_ms(trip, 50), "p95": percentile_ms(trip, 95)}
                      if trip else None}))


if __name__ == "__main__":
    main()
