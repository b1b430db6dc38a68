"""How fast a ``footstep up --rerun save`` recording grows while the robot walks with the sensor scanning.

Starts the router and the four services (the launcher of ``footstep up``, recording through its Rerun proxy),
the simulated sensor (``footstep sim-sensor``, following the robot's feet) and walks the robot across a
scenario, planning and replanning as ``footstep demo`` does, for about ``--seconds``. Then it stops everything
and reports the finished recording's size per minute of run, and the largest chunk per entity group.
Reproduce: .venv/bin/python benchmarks/rerun_growth.py [--seconds 25] [--scenario flat] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.apps.demo import Demo  # noqa: E402
from common.apps.launcher import Launcher  # noqa: E402
from common.model.messages import Feet, Pose  # noqa: E402

FINALS = {"flat": (9.0, 0.0, 0.0)}


def _walk_for(demo: Demo, scenario: str, seconds: float) -> int:
    """Plan and walk towards the scenario's goal (legs of a few metres) until ``seconds`` have passed."""
    from common.sim.worlds import goal_pose

    gx, gy, gyaw = FINALS.get(scenario) or goal_pose(scenario)
    goal = Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw)
    deadline = time.monotonic() + seconds
    legs = 0
    while time.monotonic() < deadline:
        start = demo.current_feet()
        target = demo.goal_towards(goal, start.center())
        if target is None or ((start.center().x - gx) ** 2 + (start.center().y - gy) ** 2) ** 0.5 < 0.15:
            time.sleep(0.5)
            continue
        plan = demo.plan(start, target, f"leg {legs + 1}")
        plan.goal = Feet.from_pose(target, 0.22)
        demo.walk(plan, goal, timeout=max(1.0, deadline - time.monotonic()))
        legs += 1
    return legs


def chunk_sizes(path: str) -> dict[str, dict[str, int]]:
    """Per entity group (the path's first three parts): chunk count and the largest and total chunk bytes."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, int]] = defaultdict(lambda: {"chunks": 0, "max_bytes": 0, "total_bytes": 0})
    for c in RrdReader(path).stream().to_chunks():
        group = "/".join(c.entity_path.split("/")[:4])
        n = c.to_record_batch().nbytes
        g = out[group]
        g["chunks"] += 1
        g["max_bytes"] = max(g["max_bytes"], n)
        g["total_bytes"] += n
    return dict(out)


def measure(seconds: float = 25.0, scenario: str = "flat", speed: float = 1.0, rate: float = 5.0,
            workdir: str | None = None, say=lambda s: None) -> dict[str, Any]:
    """Run the walk with a recording; the recording's size, the run's duration and the growth per minute."""
    work = Path(workdir or tempfile.mkdtemp(prefix="rerun-growth-"))
    rrd = work / "run.rrd"
    launcher = Launcher("growth", None, f"save {rrd}", str(work / "state"), str(work / "logs"), say=say)
    t0 = time.monotonic()
    demo = None
    legs = 0
    sizes: list[tuple[float, int]] = []
    stop = threading.Event()

    def sample() -> None:
        raw = Path(str(rrd) + ".partial")
        while not stop.wait(1.0):
            sizes.append((time.monotonic() - t0, raw.stat().st_size if raw.exists() else 0))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        launcher.start()
        missing = launcher.wait_ready(90.0)
        if missing:
            raise RuntimeError(f"services not up: {missing} (logs in {work / 'logs'})")
        demo = Demo(launcher, scenario, speed, say=say)
        demo.configure()
        launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", scenario, "--rate", str(rate),
                                    *launcher.common_flags()])
        demo.wait_for_terrain()
        legs = _walk_for(demo, scenario, max(1.0, seconds - (time.monotonic() - t0)))
        feet = demo.current_feet()
    finally:
        if demo is not None:
            demo.close()
        t_end = time.monotonic()
        launcher.stop()
        stop.set()
    duration = t_end - t0
    size = rrd.stat().st_size
    return {"seconds": round(duration, 1), "bytes": size, "mb_per_min": round(size / 1e6 / duration * 60.0, 2),
            "raw_samples": sizes, "legs": legs, "end_x": round(feet.center().x, 2), "recording": str(rrd),
            "chunks": chunk_sizes(str(rrd))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=25.0, help="length of the run (default: %(default)s)")
    ap.add_argument("--scenario", default="flat", help="sim world (default: %(default)s)")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated step time factor (default: %(default)s)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    args = ap.parse_args(argv)
    r = measure(args.seconds, args.scenario, args.speed)
    print(f"recording {r['recording']}: {r['bytes'] / 1e6:.2f} MB in {r['seconds']} s "
          f"= {r['mb_per_min']} MB/min ({r['legs']} walk legs, robot ends at x = {r['end_x']})")
    print(f"{'entity group':<34} {'chunks':>7} {'max chunk':>11} {'total':>11}")
    for g, v in sorted(r["chunks"].items(), key=lambda kv: -kv[1]["total_bytes"]):
        print(f"{g:<34} {v['chunks']:>7} {v['max_bytes'] / 1e3:>9.1f}kB {v['total_bytes'] / 1e6:>9.2f}MB")
    print("raw stream (s, MB): " + " ".join(f"{t:.0f}:{b / 1e6:.1f}" for t, b in r["raw_samples"][::5]))
    print(f"reproduce: .venv/bin/python benchmarks/rerun_growth.py --seconds {args.seconds} "
          f"--scenario {args.scenario} --speed {args.speed}")
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "raw_samples"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
