"""A walking run recorded as ``footstep up --rerun save`` does: services, proxy, simulated sensor, plans, walks.

Used by the growth test (tests/rerun/test_recording_growth.py) and benchmarks/rerun_growth.py.
"""
from __future__ import annotations

import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from common.apps.demo import Demo
from common.apps.launcher import Launcher
from common.model.messages import Feet, Pose

FINALS = {"flat": (9.0, 0.0, 0.0)}


def _walk_for(demo: Demo, scenario: str, seconds: float) -> tuple[int, Feet]:
    """Navigate towards the scenario's goal (the demo's loop: plans and replans as the map grows) until
    ``seconds`` have passed; the walks it started and where the feet are then."""
    from common.sim.worlds import goal_pose
    from common.walking.navigation import NavigationSettings, Navigator
    from common.walking.zenoh_link import ZenohNavigationLink

    gx, gy, gyaw = FINALS.get(scenario) or goal_pose(scenario)
    goal = Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw)
    stop = threading.Event()
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    link = ZenohNavigationLink(demo.session, demo.launcher.ns)
    try:
        rep = Navigator(link, NavigationSettings(timeout=seconds)).walk_to(goal, stop)
        stop.wait(seconds)  # the goal reached early: the sensor keeps scanning until the time is up
        feet = link.feet()
    finally:
        timer.cancel()
        link.close()
    return rep.walks, feet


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
    """Run the walk with a recording; its size and growth per minute of scanning.

    The clock starts when the sensor does (the recording before that is counted too, so the rate errs high).
    """
    work = Path(workdir or tempfile.mkdtemp(prefix="rerun-growth-"))
    work.mkdir(parents=True, exist_ok=True)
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
        t_sensor = time.monotonic() - t0
        launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", scenario, "--rate", str(rate),
                                    *launcher.common_flags()])
        demo.wait_for_terrain()
        legs, feet = _walk_for(demo, scenario, max(1.0, seconds - (time.monotonic() - t0 - t_sensor)))
    finally:
        if demo is not None:
            demo.close()
        t_end = time.monotonic()
        launcher.stop()
        stop.set()
    duration = t_end - t0 - t_sensor
    size = rrd.stat().st_size
    last = [(t, b) for t, b in sizes if t > t_sensor + 1.0][-1:]
    raw = last[0][1] / (last[0][0] - t_sensor) if last else 0.0  # the proxy's stream before it is compacted
    return {"seconds": round(duration, 1), "bytes": size, "mb_per_min": round(size / 1e6 / duration * 60.0, 2),
            "raw_mb_per_min": round(raw / 1e6 * 60.0, 2), "raw_samples": sizes, "legs": legs,
            "end_x": round(feet.center().x, 2), "recording": str(rrd), "chunks": chunk_sizes(str(rrd))}
