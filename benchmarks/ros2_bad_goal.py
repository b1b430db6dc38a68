"""What one bad goal costs the ROS 2 gateway: the issue-30 case, measured over a real router.

A ROS node (tests/ros2/rospeer.py) feeds the flat world's scans as PointCloud2, then publishes a goal_pose at
(1e12, -1e12) in the world frame (or ``--bad X Y``), then, ``--gap`` s later, a valid goal ``--ahead`` m ahead of
the robot. Reported:

  bad_to_good_path_s  the valid goal's sample -> its nav_msgs/Path on /footstep_plan (a Path ending near it)
  good_alone_path_s   a valid goal as far ahead sent alone first (no bad goal before it): the baseline
  bad_goal            what ros2/status says of the bad goal (refused counters, the last reason)

Reproduce: .venv/bin/python benchmarks/ros2_bad_goal.py [--goal-action walk|plan] [--bad X Y] [--json]
(a ``--bad`` goal within reach, away from the valid one, e.g. ``-40 40``, measures a preemption instead)
"""
from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import time
from pathlib import Path

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.ros2_gateway import ros_peer_on_flat
from common.runtime.client import FootstepClient
from tests.procs import Router, spawn, stop_stack, wait_alive

NS = "bench_badgoal"
DOMAIN = 12


def wait_path(paths: queue.Queue, start_x: float, goal_x: float, timeout: float) -> float | None:
    """Seconds until a Path whose last pose lies within 0.5 m of y = 0 and beyond ``start_x`` toward ``goal_x``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            _, path = paths.get(timeout=0.2)
        except queue.Empty:
            continue
        end = path.poses[-1].pose.position if path.poses else None
        if end is not None and abs(end.y) < 0.5 and start_x + 0.3 < end.x < goal_x + 0.5:
            return time.monotonic() - t0
    return None


def standing_x(client: FootstepClient, feet: list, walk: list, timeout: float = 90.0) -> float:
    """Wait for step control to stand (its walk FINISHED or FAILED; stopped after ``timeout``); the x of the
    robot's feet centre then."""
    deadline = time.monotonic() + timeout
    time.sleep(1.0)
    while walk and walk[-1].get("state") in ("ACTIVE", "PAUSED"):
        if time.monotonic() > deadline:
            client.request("step_control/command", {"command": "stop"}, timeout=5.0)
            break
        time.sleep(0.2)
    time.sleep(0.5)
    f = feet[-1]
    return 0.5 * (f["left"]["pose"]["position"][0] + f["right"]["pose"]["position"][0])


def run(goal_action: str, ahead: float, gap: float, timeout: float, bad: tuple[float, float] = (1e12, -1e12),
        log_dir: str | None = None) -> dict:
    router = Router()
    flags = ["--connect", router.endpoint, "--namespace", NS]
    names = [("params", []), ("terrain", []), ("planner", []), ("step_control", []),
             ("ros2", ["--ros2-domain", str(DOMAIN), "--goal-action", goal_action])]
    logs = {n: open(Path(log_dir) / f"{n}.log", "wb") if log_dir else subprocess.DEVNULL for n, _ in names}
    procs = {n: spawn(["-m", f"services.{n}", *flags, *extra], stdout=logs[n], stderr=subprocess.STDOUT)
             for n, extra in names}
    session = router.session()
    feet: list = []
    walk: list = []
    subs = [session.declare_subscriber(f"{NS}/robot/feet", lambda s: feet.append(msgpack.unpackb(s.payload.to_bytes()))),
            session.declare_subscriber(f"{NS}/step_control/feedback",
                                       lambda s: walk.append(msgpack.unpackb(s.payload.to_bytes())))]
    try:
        for n in procs:
            wait_alive(session, f"{NS}/alive/{n}", timeout=120)
        client, peer, _clouds, paths, goals = ros_peer_on_flat(session, NS, DOMAIN)
        x0 = standing_x(client, feet, walk)
        goals(peer.pose_stamped(x0 + ahead, 0.0))
        alone = wait_path(paths, x0, x0 + ahead, timeout)
        x1 = standing_x(client, feet, walk)
        while not paths.empty():
            paths.get()
        goals(peer.pose_stamped(*bad))
        time.sleep(gap)
        t_bad = time.monotonic()
        goals(peer.pose_stamped(x1 + ahead, 0.0))
        after_bad = wait_path(paths, x1, x1 + ahead, timeout)
        status = client.request("ros2/status", {})
        told = {"goals": status["goals"], "refused": {k: v for k, v in status["dropped"].items() if "refused" in k},
               "goal_refusals": status.get("goal_refusals"), "waited_s": round(time.monotonic() - t_bad, 1)}
        peer.close()
        return {"goal_action": goal_action, "bad": list(bad), "bad_to_good_path_s": None if after_bad is None else round(after_bad, 3),
                "good_alone_path_s": None if alone is None else round(alone, 3), "bad_goal": told}
    finally:
        for sub in subs:
            sub.undeclare()
        stop_stack(session, procs.values(), router)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goal-action", choices=("walk", "plan"), default="walk")
    ap.add_argument("--ahead", type=float, default=2.0, help="m: the valid goal, straight ahead of the robot")
    ap.add_argument("--gap", type=float, default=0.2, help="s between the bad goal and the valid one")
    ap.add_argument("--timeout", type=float, default=60.0, help="s to wait for the valid goal's Path")
    ap.add_argument("--bad", type=float, nargs=2, default=(1e12, -1e12), metavar=("X", "Y"),
                    help="the bad goal (default: the issue's (1e12, -1e12)); one within reach measures preemption")
    ap.add_argument("--logs", default=None, metavar="DIR", help="write each service's log to DIR/NAME.log")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = run(args.goal_action, args.ahead, args.gap, args.timeout, tuple(args.bad), args.logs)
    print(json.dumps(out) if args.json else "\n".join(f"  {k}: {v}" for k, v in out.items()))
    return 0 if out["bad_to_good_path_s"] is not None else 1


if __name__ == "__main__":
    sys.exit(main())
