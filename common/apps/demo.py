"""``footstep demo``: the whole pipeline on a simulated DRC course.

Starts everything (``footstep up``), scans the course with the simulated lidar from the robot and walks it to
its goal with the navigation library (``common.walking.navigation``, the same loop as ``footstep walk
--goal``): it plans as far as the map reaches, replans while walking as the sensor keeps scanning and stitches
every replan in without stopping, then prints a summary (``--json``: and one JSON line of it).

``--sim KEY=VALUE`` sets the simulated robot's imperfections in step control's parameter set (under
``simulation/``, e.g. ``--sim landing/sigma=[0.01,0.035,0.0]``) and ``--seed`` seeds them and the simulated
sensor (where a late box lands); a scenario such as ``flat_late_box`` makes the world itself change mid-walk.
``--step-control KEY=VALUE`` sets step control's own settings (under ``step_control/``, e.g. ``map_check=false``).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from common.apps.launcher import Launcher, Stopped, stop_on_signals
from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import Pose
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import add_session_args, open_session, rerun_spec, session_options
from common.sim.worlds import goal_pose, scenario_names
from common.walking.zenoh_link import walk_to

#: Errors a restart causes and a retry cures: no answer, a full queue, a planner whose terrain replica has not
#: synced yet.
RETRYABLE = (ErrorCode.TIMEOUT, ErrorCode.BUSY, ErrorCode.INVALID_TERRAIN_MODEL)


#: how long the demo waits for the services it started (a cold numba cache takes a minute or more)
SERVICES_UP_TIMEOUT = 240.0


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

    def perturb(self, simulation: dict[str, Any]) -> str | None:
        """Merge ``simulation`` (landing noise, slips, the seed) into step control's set; why not, if the params
        service refuses it (a step control that does not know the keys)."""
        return self.merge({"simulation": simulation})

    def merge(self, params: dict[str, Any]) -> str | None:
        """Merge ``params`` (nested sections) into step control's set; why not, if the params service refuses."""
        cur = self.call("params/sets/step_control")
        try:
            self.call("params/update", {"name": "step_control", "revision": cur["revision"], "merge": True,
                                        "params": params})
        except ServiceError as e:
            return e.message
        return None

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

    def close(self) -> None:
        self.session.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep demo", description="Scan, plan and walk a simulated DRC course with "
                                                                  "every service in its own process.")
    add_session_args(p)
    p.set_defaults(rerun=["save", "demo.rrd"])
    p.epilog = ("With --connect ENDPOINT the demo starts nothing but the simulated sensor and uses the services "
                "already running behind that router (e.g. on other machines or from docker compose).")
    p.add_argument("--scenario", default="mixed", choices=scenario_names(), help="course (default: %(default)s)")
    p.add_argument("--speed", type=float, default=None,
                   help="simulated walking time per step as a fraction of its step_duration (default: 0.5; with "
                        "--connect the running step_control's own setting unless given)")
    p.add_argument("--state-dir", default=None, help="service state (default: a fresh temporary directory)")
    p.add_argument("--log-dir", default=None, help="write each process's output to DIR/NAME.log")
    p.add_argument("--parameter-set", default=None, metavar="NAME",
                   help="planner parameter set (robot) to walk with, e.g. thormang3 (default: the planner's own)")
    p.add_argument("--json", action="store_true", help="end with one JSON line: the navigation report")
    p.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                   help="a simulated imperfection in step control's set under simulation/, e.g. "
                        "landing/sigma=[0.01,0.035,0.0] or landing/bias=[0,0.01,0,0] (repeatable)")
    p.add_argument("--step-control", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of step control's set under step_control/, e.g. map_check=false")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the simulated imperfections (simulation/seed) and of the simulated sensor")
    return p


def simulation_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--sim`` and ``--seed`` settings as a nested ``simulation`` section."""
    from services.step_control.service import parse_overrides
    out = parse_overrides(args.sim)
    if args.seed is not None:
        out["seed"] = int(args.seed)
    return out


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
        missing = launcher.wait_ready(30.0)
        waited = 30.0
        while missing and waited < SERVICES_UP_TIMEOUT and not launcher.stopping:
            print(f"  waiting for {', '.join(missing)} ({waited:.0f} s; the first start after an install compiles "
                  "the planner's kernels, about a minute)", flush=True)
            missing = launcher.wait_ready(30.0)
            waited += 30.0
        if missing:
            print(f"footstep demo: services not up: {', '.join(missing)} (logs in {log_dir})", file=sys.stderr)
            return 1
        print(f"  up: params, terrain, planner, step_control (router {launcher.endpoint})", flush=True)
        if not remote:
            print("  pids: " + ", ".join(f"{n} {launcher.pid(n)}" for n in launcher.children), flush=True)
        demo = Demo(launcher, args.scenario, args.speed if args.speed is not None else 0.5)
        if not remote or args.speed is not None:
            demo.configure()
        simulation = simulation_overrides(args)
        refused = demo.perturb(simulation) if simulation else None
        if simulation:
            print(f"  simulation: {json.dumps(simulation)}" + (f" NOT applied: {refused}" if refused else ""),
                  flush=True)
        if args.step_control:
            from services.step_control.service import parse_overrides
            tuning = parse_overrides(args.step_control)
            refused = demo.merge({"step_control": tuning})
            print(f"  step control: {json.dumps(tuning)}" + (f" NOT applied: {refused}" if refused else ""),
                  flush=True)
        if args.parameter_set:
            from common.apps.params_cli import activate_set
            if activate_set(demo.client, args.parameter_set, "planner", 120.0, out=lambda m: print(f"  {m}")) != 0:
                print(f"footstep demo: the planner did not load parameter set {args.parameter_set}", file=sys.stderr)
                return 1
        seed = ["--seed", str(args.seed)] if args.seed is not None else []
        launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", args.scenario, "--rate", "5",
                                    *seed, *launcher.common_flags()])
        version = demo.wait_for_terrain()
        print(f"  terrain: map version {version} from the simulated lidar", flush=True)
        gx, gy, gyaw = goal_pose(args.scenario)
        goal = Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw)
        rep = walk_to(demo.session, launcher.ns, goal, say=lambda m: print(f"  {m}", flush=True))
        ok = rep.reached
        print("\nsummary", flush=True)
        ms = sorted(rep.replan_ms)
        if ms:
            print(f"  replans while walking: {len(ms)}, round trip median {ms[len(ms) // 2]:.0f} ms, "
                  f"max {ms[-1]:.0f} ms", flush=True)
        print(f"  walk: {demo.feedback.get('state')}, last performed step {demo.feedback.get('last_performed')}, "
              f"{rep.walks} walk(s), {rep.stitched} plan update(s) stitched while walking ({rep.refused} refused, "
              f"{rep.failed} failed, {rep.skipped} skipped), {rep.waits} wait(s) standing ({rep.wait_s:.2f} s), "
              f"feedback went backwards {demo.backwards} times", flush=True)
        ends = f"{rep.goal_error_m:.3f} m" if rep.goal_error_m is not None else "an unknown distance (no feet)"
        print(f"  robot ends {ends} from the goal ({gx:.2f}, {gy:.2f})", flush=True)
        print(f"  terrain updates received: {demo.terrain_updates}")
        print(f"  total time {time.monotonic() - t_start:.1f} s; logs in {log_dir}")
        if args.json:
            report = rep.to_dict()
            report["backwards"] = demo.backwards
            report["simulation"] = {"settings": simulation, "applied": not refused, "refused": refused or ""}
            print(json.dumps(report), flush=True)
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
