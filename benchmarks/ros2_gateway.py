"""ROS 2 gateway costs: what a PointCloud2 and a goal cost the gateway, in process and over a real router.

  cloud_ms          one 100k-point PointCloud2 (x, y, z float32 + 4 bytes padding a point): rosbags CDR decode,
                    conversion, msgpack encode of the terrain/points message; baseline: the msgpack encode of the
                    same points as a project client sends them (no ROS), same run
  plan_out_ms       a 20-step plan to nav_msgs/Path + MarkerArray CDR (what goes on the wire after a plan)
  live_cloud_cpu_ms the gateway process's CPU time (utime + stime from /proc) per 100k-point cloud, clouds published
                    at 10 Hz for --seconds by a ROS-side publisher; baseline: its CPU per second while idle
  goal_*            goals published the way RViz does (PoseStamped on /goal_pose with rmw_zenoh's attachment),
                    goal_action plan, over a router with terrain, planner and step_control: sample -> Path received
                    by a ROS subscriber, the gateway's own split (sample -> plan, plan -> Path put), and as baseline
                    the same goal asked of planner/plan directly by a project client, same run
Reproduce: .venv/bin/python benchmarks/ros2_gateway.py [--json] [--runs N] [--seconds S]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.stats import summary
from common.model import codec
from common.model.codec import pack_array, unpack_array
from common.model.messages import Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from services.ros2 import types, wire
from services.ros2.gateway import GatewayConfig, Translator
from services.terrain.sim_sensor import SimSensor
from tests.procs import Router, spawn, stop_stack, wait_alive
from tests.ros2.rospeer import RosMessages, RosPeer

NS = "bench_ros2"
DOMAIN = 11


def bench_in_process(runs: int) -> dict:
    tr = Translator(GatewayConfig())
    tr.warm_up()
    peer = RosMessages()
    pts = np.random.default_rng(0).uniform(-5, 5, (100_000, 3)).astype("<f4")
    raw = bytes(peer.ts.serialize_cdr(peer.cloud(pts), types.POINTS))
    gw, base = [], []
    for i in range(runs):
        t0 = time.perf_counter()
        msg = tr.decode(raw, types.POINTS)
        codec.encode(tr.cloud_to_points(msg, np.zeros(3), seq=i))
        t1 = time.perf_counter()
        codec.encode({"points": pack_array(pts), "origin": [0.0, 0.0, 1.6], "stamp": time.time(), "frame": "world",
                      "seq": i})
        t2 = time.perf_counter()
        gw.append((t1 - t0) * 1e3)
        base.append((t2 - t1) * 1e3)
    plan = {"steps": [{"index": i, "foot": {"leg": "left" if i % 2 else "right",
                                            "pose": Pose.from_xyz_rpy(0.15 * i, 0.11 * (-1) ** i, 0.0).to_dict()},
                       "risk": i / 20, "valid": True} for i in range(20)]}
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        tr.encode(tr.plan_to_path(plan, time.time_ns()), types.PATH)
        tr.encode(tr.plan_to_markers(plan, time.time_ns()), types.MARKERS)
        out.append((time.perf_counter() - t0) * 1e3)
    return {"cloud_bytes": len(raw), "cloud_ms": summary(gw, 3), "cloud_baseline_ms": summary(base, 3),
            "cloud_ratio": round(statistics.median(gw) / statistics.median(base), 2), "plan_out_ms": summary(out, 3)}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def ros_peer_on_flat(session, ns: str, domain: int) -> tuple[FootstepClient, RosPeer, Any, Any, Any]:
    """A ROS peer (as RViz would be) on a gateway whose terrain has mapped the sim sensor's ``flat`` clouds, sent
    over /points: (client, peer, its /points publisher, a /footstep_plan subscription, its /goal_pose publisher)."""
    client = FootstepClient(session, ns)
    peer = RosPeer(session, domain, name="bench_rviz")
    clouds = peer.publisher("/points", types.POINTS, wire.QOS_SENSOR)
    sensor = SimSensor("flat")
    for _ in range(8):
        clouds(peer.cloud(unpack_array(sensor.step()["points"])))
        time.sleep(0.15)
    deadline = time.monotonic() + 30
    while client.request("terrain/status", {}).get("version", 0) < 1 and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)
    paths = peer.subscription("/footstep_plan", types.PATH)
    goals = peer.publisher("/goal_pose", types.POSE)
    time.sleep(0.5)
    return client, peer, clouds, paths, goals


def bench_live(runs: int, seconds: float) -> dict:
    router = Router()
    flags = ["--connect", router.endpoint, "--namespace", NS]
    names = [("terrain", []), ("planner", []), ("step_control", ["--param", "simulation/speed_factor=0.05"]),
             ("ros2", ["--ros2-domain", str(DOMAIN), "--goal-action", "plan"])]
    procs = {n: spawn(["-m", f"services.{n}", *flags, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for n, extra in names}
    session = router.session()
    try:
        for n in procs:
            wait_alive(session, f"{NS}/alive/{n}", timeout=90)
        client, peer, clouds, paths, goals = ros_peer_on_flat(session, NS, DOMAIN)
        e2e, plan_s, out_s, planning, direct = [], [], [], [], []
        for i in range(runs):
            x, y = 0.8 + 0.1 * (i % 3), 0.1 * ((i % 2) * 2 - 1)
            msg = peer.pose_stamped(x, y)
            t = time.monotonic()
            goals(msg)
            try:
                paths.get(timeout=15)
            except Exception:
                raise SystemExit(f"no Path for goal {i}: {client.request('ros2/status', {})['last_goal']}") from None
            e2e.append((time.monotonic() - t) * 1e3)
            time.sleep(0.2)
            last = client.request("ros2/status", {})["last_goal"]
            plan_s.append(last["plan_s"] * 1e3)
            out_s.append(last["path_after_plan_s"] * 1e3)
            planning.append(float(last.get("planning_time") or 0.0) * 1e3)
            req = StepPlanRequest(goal=Pose.from_xyz_rpy(x, y, 0.0), id=f"direct-{i}", max_planning_time=2.0)
            t = time.monotonic()
            client.plan(req)
            direct.append((time.monotonic() - t) * 1e3)
        pid = procs["ros2"].pid
        c0 = cpu_seconds(pid)
        time.sleep(seconds)
        idle = (cpu_seconds(pid) - c0) / seconds
        big = peer.cloud(np.random.default_rng(1).uniform([-2, -2, 0], [4, 2, 0.002], (100_000, 3)).astype("<f4"))
        before = client.request("ros2/status", {})
        c0, t0 = cpu_seconds(pid), time.monotonic()
        n = 0
        while time.monotonic() - t0 < seconds:
            clouds(big)
            n += 1
            time.sleep(max(0.0, t0 + n * 0.1 - time.monotonic()))
        time.sleep(0.5)
        busy = cpu_seconds(pid) - c0
        after = client.request("ros2/status", {})
        forwarded = after["clouds"] - before["clouds"]
        cloud_cpu = (busy - idle * (time.monotonic() - t0)) / max(1, forwarded) * 1e3
        peer.close()
        return {"live_cloud_cpu_ms": round(cloud_cpu, 2), "live_clouds": forwarded, "live_clouds_sent": n,
                "idle_cpu_ms_per_s": round(idle * 1e3, 2),
                "goal_sample_to_path_ms": summary(e2e, 3), "goal_sample_to_plan_ms": summary(plan_s, 3),
                "goal_plan_to_path_put_ms": summary(out_s, 3), "goal_planner_planning_ms": summary(planning, 3),
                "goal_direct_plan_round_trip_ms": summary(direct, 3),
                "goal_overhead_ms": round(statistics.median(e2e) - statistics.median(direct), 1)}
    finally:
        stop_stack(session, procs.values(), router)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the 10 Hz cloud stream (and the idle baseline)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    ap.add_argument("--no-live", action="store_true", help="only the in-process measurements")
    args = ap.parse_args()
    out = bench_in_process(args.runs)
    if not args.no_live:
        out.update(bench_live(max(3, args.runs // 2), args.seconds))
    rows = [(k, v if not isinstance(v, dict) else f"median {v['median']}  p95 {v['p95']}  (n {v['n']})")
            for k, v in out.items()]
    width = max(len(k) for k, _ in rows)
    print(f"ROS 2 gateway ({os.cpu_count()} cores); reproduce: .venv/bin/python benchmarks/ros2_gateway.py"
          f" --runs {args.runs} --seconds {args.seconds:g}")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    print("  targets: cloud <= 10 ms (cloud_ms, live_cloud_cpu_ms); goal plans within 150 ms of the sample "
          "(goal_sample_to_plan_ms); Path on the wire within 50 ms of the plan (goal_plan_to_path_put_ms)")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
