"""``footstep demo``: the whole pipeline on a simulated DRC course.

Starts everything (``footstep up``), scans the course with the simulated lidar from the robot, plans across
it, walks the plan with the simulated controller while the sensor keeps scanning, replans from the first
changeable step halfway and stitches the new plan in without stopping, then prints a summary.
"""
from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from common.apps.launcher import Launcher, Stopped, stop_on_signals
from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Feet, Pose, StepPlan, StepPlanRequest, other_leg
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import add_session_args, open_session, rerun_spec, session_options
from common.sim.worlds import SCENARIOS, goal_pose

#: Errors a restart causes and a retry cures: no answer, a full queue, a planner whose terrain replica has not
#: synced yet.
RETRYABLE = (ErrorCode.TIMEOUT, ErrorCode.BUSY, ErrorCode.INVALID_TERRAIN_MODEL)


class Demo:
    """One run of the demo against a running launcher."""

    def __init__(self, launcher: Launcher, scenario: str, speed: float, say=print):
        self.launcher = launcher
        self.scenario = scenario
        self.speed = speed
        self.say = say
        self.session = open_session(session_options(connect=launcher.endpoint, mode="client",
                                                    namespace=launcher.ns))
        self.client = FootstepClient(self.session, launcher.ns)
        self.terrain_updates = 0
        self.feedback: dict[str, Any] = {}
        self.feedback_seen = threading.Event()
        self.backwards = 0
        self.planning: list[dict[str, Any]] = []
        self._last_idx = (-1, -1)
        self.session.declare_subscriber(self.client.key("terrain/update"), self._on_update)
        self.session.declare_subscriber(self.client.key("step_control/feedback"), self._on_feedback)

    def call(self, suffix: str, req: Any = None, timeout: float = 10.0, retry_for: float = 30.0) -> Any:
        """A request that waits out a service being restarted by the launcher (nobody answers, it times out, or a
        restarted planner has no terrain map yet)."""
        deadline = time.monotonic() + retry_for
        while True:
            try:
                return self.client.request(suffix, req, timeout=timeout)
            except ServiceError as e:
                if e.code not in RETRYABLE or time.monotonic() > deadline:
                    raise
                self.say(f"  {suffix}: {e.message}; retrying")
                time.sleep(0.5)

    def _on_update(self, _s: Any) -> None:
        self.terrain_updates += 1

    def _on_feedback(self, s: Any) -> None:
        try:
            fb, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
        except codec.DecodeError:
            return
        idx = (fb.get("last_performed", -1), fb.get("first_changeable", -1))
        if fb.get("walk_id") == self.feedback.get("walk_id") and (idx[0] < self._last_idx[0]):
            self.backwards += 1
        self._last_idx = idx
        self.feedback = fb
        self.feedback_seen.set()

    def configure(self) -> None:
        """Make the simulated controller walk at the demo's speed (a live parameter update)."""
        cur = self.call("params/sets/step_control")
        self.call("params/update", {"name": "step_control", "revision": cur["revision"], "merge": True,
                                              "params": {"simulation": {"speed_factor": self.speed}}})

    def wait_for_terrain(self, min_version: int = 3, timeout: float = 60.0) -> int:
        """Wait until the planner's replica holds a map built from a few scans."""
        deadline = time.monotonic() + timeout
        version = -1
        while time.monotonic() < deadline:
            try:
                version = int(self.client.request("planner/status", timeout=2.0).get("terrain_version", -1))
            except ServiceError:
                version = -1
            if version >= min_version:
                return version
            time.sleep(0.3)
        raise SystemExit(f"footstep demo: the planner has no terrain map after {timeout} s (version {version})")

    def current_feet(self, timeout: float = 30.0) -> Feet:
        got: list[Feet] = []
        ev = threading.Event()

        def on(s: Any) -> None:
            got.append(Feet.from_dict(codec.decode(s.payload.to_bytes(), str(s.encoding))[0]))
            ev.set()

        sub = self.session.declare_subscriber(self.client.key("robot/feet"), on)
        try:
            if not ev.wait(timeout):
                raise SystemExit("footstep demo: step_control publishes no robot/feet")
        finally:
            sub.undeclare()
        return got[-1]

    def plan(self, start: Feet | None, goal: Pose, label: str, time_budget: float = 2.0,
             first_leg: str = "auto", retry_for: float = 30.0) -> StepPlan:
        req = StepPlanRequest(id=f"{label}-{uuid.uuid4().hex[:6]}", goal=goal, start=start,
                              max_planning_time=time_budget, start_foot=first_leg)
        t0 = time.monotonic()
        result = self.call("planner/plan", req.to_dict(), timeout=time_budget + 10.0, retry_for=retry_for)
        stats = result.get("stats", {})
        plan = StepPlan.from_dict(result["plan"])
        self.planning.append({"label": label, "round_trip_s": time.monotonic() - t0, "steps": len(plan.steps),
                              "planning_time_s": stats.get("planning_time"),
                              "time_to_first_s": stats.get("time_to_first_solution"),
                              "epsilon": plan.final_epsilon, "cost": plan.cost})
        self.say(f"  {label}: {len(plan.steps)} steps, cost {plan.cost:.2f}, planned in "
                 f"{stats.get('planning_time', float('nan')):.3f} s (first solution "
                 f"{stats.get('time_to_first_solution', float('nan')):.3f} s), terrain v{plan.terrain_version}")
        return plan

    def goal_towards(self, final: Pose, origin: Pose, attempts: int = 10) -> Pose | None:
        """The stance nearest to ``final`` on the line from ``origin`` whose feet both stand on mapped ground.

        The sensor cannot see behind the ramp from the start, so the first plan goes as far as the map reaches
        and later replans, made with the map the walking robot keeps scanning, go on to the goal. When nothing
        ahead is mapped yet (the ground right in front of the feet is in the sensor's blind spot), it waits for
        a few more scans.
        """
        dx, dy = final.x - origin.x, final.y - origin.y
        dist = (dx * dx + dy * dy) ** 0.5
        if dist < 0.3:
            return final
        fractions = [1.0 - k * 0.1 / dist for k in range(int((dist - 0.3) / 0.1) + 1)]
        cands = [Pose.from_xyz_rpy(origin.x + f * dx, origin.y + f * dy, 0.0, yaw=final.yaw) for f in fractions]
        pos = []
        for c in cands:
            feet = Feet.from_pose(c, 0.22)
            pos += [[feet.left.pose.x, feet.left.pose.y], [feet.right.pose.x, feet.right.pose.y]]
        for _ in range(attempts):
            try:
                out = self.client.request("terrain/query", {"positions": pos, "yaw": final.yaw,
                                                            "fields": ["support"], "format": "list"})
            except ServiceError:
                return final
            sup, unk = out["support"]["support"], out["support"]["unknown_fraction"]
            for i, c in enumerate(cands):
                if all((sup[2 * i + j] or 0) >= 0.95 and (unk[2 * i + j] if unk[2 * i + j] is not None else 1) < 0.02
                       for j in (0, 1)):
                    return c
            time.sleep(0.5)
        return None

    def replan_from_first_changeable(self, plan: StepPlan, goal: Pose) -> StepPlan | None:
        """A new plan that starts at the first changeable step of the walk, for stitching."""
        by_index = {s.index: s for s in plan.steps}
        fc = int(self.feedback.get("first_changeable", -1))
        if fc + 2 in by_index:
            fc += 1  # planning takes about a step's time: pivot one step later so the walk does not overtake it
        if fc not in by_index or (fc - 1 not in by_index and fc != plan.steps[0].index):
            return None
        pivot = by_index[fc]
        other = by_index.get(fc - 1)
        other_foot = other.foot if other is not None else plan.start[other_leg(pivot.foot.leg)]
        stance = Feet(pivot.foot, other_foot) if pivot.foot.leg == "left" else Feet(other_foot, pivot.foot)
        tail = self.plan(stance, goal, "replan", first_leg=other_leg(pivot.foot.leg), retry_for=1.0)
        steps = [pivot.copy()]
        for i, s in enumerate(tail.steps):
            s.index = fc + 1 + i
            steps.append(s)
        if len(steps) > 1 and steps[1].foot.leg == pivot.foot.leg:
            return None
        tail.steps = steps
        tail.start = plan.start
        return tail

    def walk(self, plan: StepPlan, final: Pose, timeout: float = 300.0, max_replans: int = 6) -> dict[str, Any]:
        """Execute ``plan``; while walking, replan from the first changeable step (further, as the map grows)
        and stitch the new plan in without stopping."""
        reply = self.call("step_control/execute", {"plan": plan.to_dict()})
        walk_id = reply.get("walk_id")
        self.say(f"  walking: walk {walk_id}, {reply.get('queue_size')} steps queued")
        stitched = 0
        replan_at = plan.steps[0].index + max(1, len(plan.steps) // 3)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            time.sleep(0.05)
            fb = self.feedback
            if fb.get("walk_id") != walk_id:
                continue
            if fb.get("state") in ("FINISHED", "FAILED"):
                break
            if fb.get("state") == "PAUSED" and fb.get("recovered"):
                self.say("  step_control came back from its journal paused mid-walk: resuming")
                self.call("step_control/command", {"command": "resume"})
                time.sleep(0.3)
                continue
            done, fc = fb.get("last_performed", -1), fb.get("first_changeable", -1)
            if stitched >= max_replans or done < replan_at or fc >= plan.steps[-1].index:
                continue
            goal_is_final = plan.goal is not None and _distance(plan.goal.center(), final) < 0.05
            if goal_is_final and stitched > 0:
                continue
            target = final if goal_is_final else self.goal_towards(final, self.current_feet().center(), 1)
            replan_at = done + 1
            if target is None:
                continue
            if not goal_is_final and plan.goal is not None and \
                    _distance(target, final) > _distance(plan.goal.center(), final) - 0.2 and stitched > 0:
                continue
            try:
                new = self.replan_from_first_changeable(plan, target)
            except ServiceError as e:
                self.say(f"  replanning failed: {e}")
                continue
            if new is None:
                continue
            try:
                up = self.client.request("step_control/execute", {"plan": new.to_dict(), "mode": "update"})
            except ServiceError as e:
                self.say(f"  the new plan was refused: {e}")
                continue
            stitched += 1
            plan = new
            plan.goal = Feet.from_pose(target, 0.22)
            replan_at = done + max(1, (plan.steps[-1].index - done) // 2)
            self.say(f"  stitched a new plan at step {up.get('pivot')} while walking "
                     f"({len(up.get('replaced', []))} steps replaced, {len(up.get('added', []))} added)"
                     f" towards ({target.x:.2f}, {target.y:.2f})")
        return {"feedback": self.feedback, "stitched": stitched}

    def close(self) -> None:
        self.session.close()


def _distance(a: Pose, b: Pose) -> float:
    return ((a.x - b.x) ** 2 + (a.y - b.y) ** 2) ** 0.5


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep demo", description="Scan, plan and walk a simulated DRC course with "
                                                                  "every service in its own process.")
    add_session_args(p)
    p.set_defaults(rerun=["save", "demo.rrd"])
    p.epilog = ("With --connect ENDPOINT the demo starts nothing but the simulated sensor and uses the services "
                "already running behind that router (e.g. on other machines or from docker compose).")
    p.add_argument("--scenario", default="mixed", choices=sorted(SCENARIOS), help="course (default: %(default)s)")
    p.add_argument("--speed", type=float, default=None,
                   help="simulated walking time per step as a fraction of its step_duration (default: 0.5; with "
                        "--connect the running step_control's own setting unless given)")
    p.add_argument("--state-dir", default=None, help="service state (default: a fresh temporary directory)")
    p.add_argument("--log-dir", default=None, help="write each process's output to DIR/NAME.log")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    state = args.state_dir or tempfile.mkdtemp(prefix="footstep-demo-")
    log_dir = args.log_dir or str(Path(state) / "logs")
    remote = bool(args.connect)
    endpoint = args.connect[0] if remote else (args.listen[0] if args.listen else None)
    t_start = time.monotonic()
    if remote:
        print(f"footstep demo: scenario {args.scenario}; using the services behind {endpoint} (the recording is "
              f"up to their own --rerun flags)", flush=True)
    else:
        print(f"footstep demo: scenario {args.scenario}; starting the router and the four services", flush=True)
    stop_on_signals()
    launcher = Launcher(args.namespace, endpoint, "off" if remote else rerun_spec(args), state, log_dir)
    demo = None
    ok = False
    stopped: Stopped | None = None
    try:
        if not remote:
            launcher.start()
        missing = launcher.wait_ready(90.0)
        if missing:
            print(f"footstep demo: services not up: {', '.join(missing)} (logs in {log_dir})", file=sys.stderr)
            return 1
        print(f"  up: params, terrain, planner, step_control (router {launcher.endpoint})", flush=True)
        if not remote:
            print("  pids: " + ", ".join(f"{n} {launcher.pid(n)}" for n in launcher.children), flush=True)
        demo = Demo(launcher, args.scenario, args.speed if args.speed is not None else 0.5)
        if not remote or args.speed is not None:
            demo.configure()
        launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", args.scenario, "--rate", "5",
                                    *launcher.common_flags()])
        version = demo.wait_for_terrain()
        print(f"  terrain: map version {version} from the simulated lidar", flush=True)
        gx, gy, gyaw = goal_pose(args.scenario)
        goal = Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw)
        stitched = 0
        fb: dict[str, Any] = {}
        for leg in range(12):
            start = demo.current_feet()
            if _distance(start.center(), goal) < 0.15:
                break
            target = demo.goal_towards(goal, start.center())
            if target is None:
                print(f"  nothing mapped ahead of ({start.center().x:.2f}, {start.center().y:.2f})", flush=True)
                break
            try:
                plan = demo.plan(start, target, "plan" if leg == 0 else f"plan {leg + 1}")
            except ServiceError as e:
                print(f"  planning from ({start.center().x:.2f}, {start.center().y:.2f}) failed: {e}", flush=True)
                break
            plan.goal = Feet.from_pose(target, 0.22)
            out = demo.walk(plan, goal)
            fb = out["feedback"]
            stitched += out["stitched"]
            if fb.get("state") != "FINISHED":
                break
        out = {"feedback": fb, "stitched": stitched}
        end = demo.current_feet()
        centre = end.center()
        dist = ((centre.x - gx) ** 2 + (centre.y - gy) ** 2) ** 0.5
        ok = fb.get("state") == "FINISHED" and dist < 0.25
        print("\nsummary", flush=True)
        for p in demo.planning:
            print(f"  {p['label']:<7} {p['steps']:>3} steps  planning {p['planning_time_s'] or float('nan'):.3f} s  "
                  f"first solution {p['time_to_first_s'] or float('nan'):.3f} s  round trip {p['round_trip_s']:.3f} s")
        print(f"  walk: {fb.get('state')}, last performed step {fb.get('last_performed')}, "
              f"{out['stitched']} plan update(s) stitched while walking, feedback went backwards {demo.backwards} times")
        print(f"  robot ends at ({centre.x:.2f}, {centre.y:.2f}), {dist:.2f} m from the goal ({gx:.2f}, {gy:.2f})")
        print(f"  terrain updates received: {demo.terrain_updates}")
        print(f"  total time {time.monotonic() - t_start:.1f} s; logs in {log_dir}")
    except Stopped as e:
        stopped = e
        print(f"footstep demo: {e}: stopping everything it started", flush=True)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
        if demo is not None:
            demo.close()
        launcher.stop()
        if launcher.recording:
            print(f"  recording: {launcher.recording} (open it with: rerun {launcher.recording})")
    if stopped is not None:
        return 128 + stopped.signum
    print("footstep demo: " + ("reached the goal" if ok else "did NOT reach the goal"), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
