"""The long course, whole system: router, four services and the simulated sensor following the robot, walking
``long_trail`` (50 m, winding, a dead end; ``common.sim.long_trail``) to its goal with ``footstep walk --goal``.

    python benchmarks/long_walk.py [--runs 3] [--via X,Y[,YAW] ...] [--goal X Y YAW] [--set default]
                                   [--speed 0.5] [--timeout 900] [--log-dir DIR]

Each run starts a fresh stack in a fresh state directory (``common.apps.launcher``, as the demo that
benchmarks/live_walk.py runs does; seeded with the step tables setup built, the checkout warmed up once), adds
``footstep sim-sensor --scenario long_trail``, and walks with ``footstep walk --goal ... [--via ...] --json``,
watched from outside over Zenoh (``live_walk_perturbed.Observer``: ``robot/feet``, step control's feedback and
navigation, and ``planner/body_path/result``). Every process is stopped by its pid, on Ctrl-C too.

Per run: reached (the simulator's last reported feet, their centre within 0.05 m of the goal; not the plan), that
goal error, the distance the feet centre walked, the navigation's duration, walks started, the seconds it stood
waiting for a replan (total, longest), replan round trips, body path times (the planner's ``elapsed_ms`` on
``planner/body_path/result``, or a ``body_path_ms`` list in the navigation report; none on a tree without
either), landings the true terrain rejects (``walk_judge``), waypoints passed of those given, and the resident
memory (``VmRSS`` of ``/proc/PID/status``) of the terrain and planner processes once the robot has walked its first
metre and at the walk's end. The table's header also gives a sim-sensor scan's time on ``long_trail`` against ``flat``.

The last line is one JSON object: {"runs", "reached", "goal_error_m" (the worst run), "distance_m",
"duration_s" (means), "walks" (total), "waits_s": {"total", "max"}, "replan_ms": {"median", "p95"},
"body_path_ms": {"median", "p95"} (null without a sample), "terrain_rss_mb": {"start", "end"},
"planner_rss_mb": {"start", "end"} (of the run that grew most)}.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from live_walk import fmt, header, last_json, seed_state, stop_on_signals, warm_up
from live_walk_perturbed import GOAL_TOLERANCE, Observer, landings_from_feet
from walk_judge import Limits, judge_walk

from benchmarks.stats import p50, p95, rss_mb

SCENARIO = "long_trail"
FIRST_METRE = 1.0


class TrailObserver(Observer):
    """The live-loop observer, also collecting the planner's body path answers."""

    def __init__(self, endpoint: str, namespace: str = "footstep"):
        super().__init__(endpoint, namespace)
        self.body_path_ms: list[float] = []
        self.last_body_path: dict[str, Any] = {}
        self.log: list[str] = []  # every navigation message and body path answer, timed, for events.txt
        self._last_message = ""
        self._t0 = time.monotonic()

    def _run(self) -> None:
        super()._run()
        if self._session is not None:
            self._subs.append(self._session.declare_subscriber(f"{self.ns}/planner/body_path/result", self._on_path))

    def _on_path(self, sample: Any) -> None:
        try:
            got = self._decode(sample)
            ms = float(got["elapsed_ms"])
        except Exception:
            return
        with self._lock:
            self.body_path_ms.append(ms)
            self.last_body_path = got
            self.log.append(f"{time.monotonic() - self._t0:8.2f} body path {_body_path_brief(got)}")

    def _on_navigation(self, sample: Any) -> None:
        super()._on_navigation(sample)
        progress = self._decode(sample)
        msg = progress.get("message") if isinstance(progress, dict) else None
        with self._lock:
            if msg and msg != self._last_message:
                self._last_message = msg
                self.log.append(f"{time.monotonic() - self._t0:8.2f} {msg}")

    def walked(self) -> float:
        """Metres the feet centre has moved so far, landing by landing."""
        with self._lock:
            feet = [f for _, f in self.feet]
        return path_length([centre(f) for f in feet])


def centre(feet: dict[str, Any]) -> tuple[float, float]:
    """The feet's centre, x and y."""
    lp, rp = feet["left"]["pose"]["position"], feet["right"]["pose"]["position"]
    return 0.5 * (lp[0] + rp[0]), 0.5 * (lp[1] + rp[1])


def path_length(points: list[tuple[float, float]]) -> float:
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(points, points[1:])))


class MemoryWatch:
    """Samples the terrain and planner processes' memory with the distance walked, twice a second."""

    def __init__(self, launcher: Any, observer: TrailObserver):
        self.launcher, self.observer = launcher, observer
        self.samples: list[tuple[float, float | None, float | None]] = []  # (walked m, terrain MB, planner MB)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="memory", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(0.5)

    def sample(self) -> None:
        self.samples.append((self.observer.walked(), rss_mb(self.launcher.pid("terrain")),
                             rss_mb(self.launcher.pid("planner"))))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sample()

    def span(self, which: int) -> dict[str, float | None]:
        """{start, end}: the memory once the first metre was walked (the first sample if never) and at the end."""
        vals = [(d, s[which]) for s in self.samples for d in (s[0],) if s[which] is not None]
        if not vals:
            return {"start": None, "end": None}
        start = next((v for d, v in vals if d >= FIRST_METRE), vals[0][1])
        return {"start": round(start, 1), "end": round(vals[-1][1], 1)}


def scan_times(count: int = 8) -> dict[str, float]:
    """Median ms of one sim-sensor scan (alternating lidar and camera frames, as the sensor sends them) on ``flat``
    and on ``long_trail``, measured in this process, the world's first (scene-building) scan left out."""
    import numpy as np

    from services.terrain.sim_sensor import SimSensor
    out = {}
    for name in ("flat", SCENARIO):
        sensor = SimSensor(name)
        sensor.step()
        times = []
        for _ in range(count):
            t = time.perf_counter()
            sensor.step()
            times.append(1e3 * (time.perf_counter() - t))
        out[name] = float(np.median(times))
    return out


def configure(client: Any, speed: float) -> None:
    """The simulated controller walks at ``speed`` (step control's ``simulation/speed_factor``), as the demo sets it."""
    cur = client.request("params/sets/step_control", timeout=10.0)
    client.request("params/update", {"name": "step_control", "revision": cur["revision"], "merge": True,
                                     "params": {"simulation": {"speed_factor": speed}}}, timeout=10.0)


def wait_for_terrain(client: Any, timeout: float = 60.0) -> int:
    """Wait until the planner's replica holds a map built from a few scans (as the demo does)."""
    from common.model.errors import ServiceError
    deadline, version = time.monotonic() + timeout, -1
    while time.monotonic() < deadline:
        try:
            version = int(client.request("planner/status", timeout=2.0).get("terrain_version", -1))
        except ServiceError:
            version = -1
        if version >= 3:
            return version
        time.sleep(0.3)
    raise RuntimeError(f"the planner has no terrain map after {timeout:g} s (version {version})")


def walk_command(endpoint: str, goal: tuple[float, float, float], via: list[str]) -> list[str]:
    """``footstep walk --via ... --goal X Y YAW --json`` against the run's router."""
    cmd = [sys.executable, "-m", "common.apps.cli", "walk", *(a for v in via for a in ("--via", v))]
    return cmd + ["--goal", *(f"{v:.6f}" for v in goal), "--json", "--connect", endpoint]


def one_run(k: int, args: argparse.Namespace, logs: Path, tables: Path) -> dict[str, Any]:
    """One fresh stack walking the trail: the run's figures."""
    from common.apps.launcher import Launcher
    from common.pluginlib.config import parameter_sets
    from common.runtime.client import FootstepClient
    from common.runtime.router import free_port
    from common.runtime.zenoh_session import open_session, session_options
    from common.sim.worlds import make_world
    state = Path(tempfile.mkdtemp(prefix="long-walk-"))
    seed_state(state, tables)
    run_logs = logs / f"run-{k}"
    run_logs.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    launcher = Launcher("footstep", endpoint, "off", str(state), str(run_logs),
                        say=lambda m: print(f"#   launcher: {m}", file=sys.stderr, flush=True))
    observer, memory, session = TrailObserver(endpoint), None, None
    world = make_world(SCENARIO)
    if args.goal:
        world.goal = tuple(args.goal)
    out: dict[str, Any] = {"reached": False, "error": ""}
    try:
        launcher.start()
        missing, waited = launcher.wait_ready(60.0), 60.0
        while missing and waited < 240.0:
            missing, waited = launcher.wait_ready(30.0), waited + 30.0
        if missing:
            raise RuntimeError(f"services not up: {', '.join(missing)} (logs in {run_logs})")
        session = open_session(session_options(connect=endpoint, mode="client", namespace="footstep"))
        client = FootstepClient(session, "footstep")
        configure(client, args.speed)
        if args.set != "default":
            from common.apps.params_cli import activate_set
            if activate_set(client, args.set, "planner", 120.0, out=lambda _m: None) != 0:
                raise RuntimeError(f"the planner did not load parameter set {args.set}")
        observer.start()
        launcher.add("sim_sensor", ["-m", "services.terrain.sim_sensor", "--scenario", SCENARIO, "--rate", "5",
                                    *launcher.common_flags()])
        wait_for_terrain(client)
        memory = MemoryWatch(launcher, observer)
        memory.start()
        env = dict(os.environ, PYTHONPATH=str(ROOT), FOOTSTEP_STATE_DIR=str(state))
        t0 = time.monotonic()
        with open(run_logs / "walk.log", "w") as err:
            try:
                proc = subprocess.run(walk_command(endpoint, world.goal, args.via), cwd=str(state), env=env,
                                      stdout=subprocess.PIPE, stderr=err, text=True, timeout=args.timeout)
                stdout = proc.stdout
            except subprocess.TimeoutExpired as e:
                stdout = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
                out["error"] = f"no end within {args.timeout:g} s"
        out["wall_s"] = time.monotonic() - t0
        (run_logs / "walk.json").write_text(stdout)
        rep = last_json(stdout) or {}
        if not rep.get("navigation"):
            failed = rep.get("error") if isinstance(rep.get("error"), dict) else {"message": rep.get("error")}
            why = f"{failed.get('code') or 'walk'}: {failed.get('message') or 'printed no report'}"
            out["error"] = out["error"] or why[:200]
        out.update(judge(world, rep.get("navigation") or {}, observer, parameter_sets()[args.set]))
    except RuntimeError as e:
        out["error"] = str(e)
    finally:
        if memory is not None:
            memory.close()
        observer.close()
        if session is not None:
            session.close()
        launcher.stop()
        keep_for_diagnosis(state, run_logs, observer)
        shutil.rmtree(state, ignore_errors=True)
    out["terrain_rss_mb"] = memory.span(1) if memory else {"start": None, "end": None}
    out["planner_rss_mb"] = memory.span(2) if memory else {"start": None, "end": None}
    return out


def keep_for_diagnosis(state: Path, run_logs: Path, observer: TrailObserver) -> None:
    """Keep what a run leaves to read afterwards: the terrain service's last saved map and the feet the simulator
    reported, landing by landing (``feet.json``), and every navigation message and body path answer, timed
(``events.txt``)."""
    for saved in state.glob("*/terrain/map.fmap"):
        shutil.copy2(saved, run_logs / "map.fmap")
    with observer._lock:
        feet = [f for _, f in observer.feet]
        log = list(observer.log)
    (run_logs / "feet.json").write_text(json.dumps(feet))
    (run_logs / "events.txt").write_text("\n".join(log) + "\n")


def judge(world: Any, nav: dict[str, Any], observer: TrailObserver, params: Any) -> dict[str, Any]:
    """A run's figures from the navigation report and what the observer saw (the feet the simulator reported)."""
    with observer._lock:
        feet = list(observer.feet)
        body = list(observer.body_path_ms)
    body += [float(v) for v in nav.get("body_path_ms") or []] if not body else []
    error = end = None
    if feet:
        cx, cy = centre(feet[-1][1])
        error, end = math.hypot(cx - world.goal[0], cy - world.goal[1]), [round(cx, 3), round(cy, 3)]
    landings = landings_from_feet(feet)
    judged = judge_walk(world, landings, [], Limits.from_params(params))
    return {"reached": error is not None and error <= GOAL_TOLERANCE, "goal_error_m": error, "end_xy": end,
            "events": [str(e)[:200] for e in nav.get("events") or observer.nav_messages][-8:],
            "last_body_path": _body_path_brief(observer.last_body_path),
            "distance_m": path_length([centre(f) for _, f in feet]), "duration_s": nav.get("duration_s"),
            "walks": nav.get("walks"), "wait_total_s": nav.get("wait_s"), "wait_max_s": nav.get("max_wait_s"),
            "replan_ms": [float(v) for v in nav.get("replan_ms") or []], "body_path_ms": body,
            "landings": judged["landings"], "invalid": judged["invalid"], "faults": judged["faults"][:10],
            "waypoints": nav.get("waypoints"), "state": nav.get("state"), "unreachable": nav.get("unreachable") or "",
            "message": str(nav.get("message") or "")[:160]}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The JSON line: the runs' figures together (see the module doc for which run or aggregate each is)."""
    def values(key: str) -> list[float]:
        return [float(r[key]) for r in runs if r.get(key) is not None]

    def pct(samples: list[float]) -> dict[str, float | None] | None:
        return {"median": _round(p50(samples)), "p95": _round(p95(samples))} if samples else None

    def grown(key: str) -> dict[str, float | None]:
        spans = [r[key] for r in runs if r.get(key, {}).get("start") is not None]
        return max(spans, key=lambda s: s["end"] - s["start"]) if spans else {"start": None, "end": None}
    errors = values("goal_error_m")
    replans = [v for r in runs for v in r.get("replan_ms", [])]
    body = [v for r in runs for v in r.get("body_path_ms", [])]
    return {"runs": len(runs), "reached": sum(1 for r in runs if r.get("reached")),
            "goal_error_m": _round(max(errors)) if errors else None,
            "distance_m": _round(statistics.mean(values("distance_m")), 2) if values("distance_m") else None,
            "duration_s": _round(statistics.mean(values("duration_s")), 1) if values("duration_s") else None,
            "walks": int(sum(values("walks"))),
            "waits_s": {"total": _round(sum(values("wait_total_s")), 2),
                        "max": _round(max(values("wait_max_s")), 2) if values("wait_max_s") else None},
            "replan_ms": pct(replans) or {"median": None, "p95": None},
            "body_path_ms": pct(body) or {"median": None, "p95": None},
            "terrain_rss_mb": grown("terrain_rss_mb"), "planner_rss_mb": grown("planner_rss_mb")}


def _round(v: float | None, digits: int = 3) -> float | None:
    return None if v is None else round(float(v), digits)


def table(runs: list[dict[str, Any]], total: dict[str, Any]) -> list[str]:
    """One row per run, then the runs together."""
    def mb(span: dict[str, Any]) -> str:
        return f"{fmt(span.get('start'), '5.0f')}>{fmt(span.get('end'), '<5.0f')}"
    lines = [f"{'run':<6}{'reached':>8}{'err m':>8}{'dist m':>8}{'dur s':>7}{'walks':>6}{'wait s':>7}{'max s':>6}"
             f"{'rp med':>8}{'rp p95':>8}{'bp p95':>8}{'invalid':>8}{'via':>6}  {'terrain MB':<12}{'planner MB':<12}ended"]
    for k, r in enumerate(runs, 1):
        rp, bp = r.get("replan_ms", []), r.get("body_path_ms", [])
        lines.append(f"{k:<6}{'yes' if r.get('reached') else 'no':>8}{fmt(r.get('goal_error_m'), '8.3f')}"
                     f"{fmt(r.get('distance_m'), '8.1f')}{fmt(r.get('duration_s'), '7.0f')}{fmt(r.get('walks'), '6d')}"
                     f"{fmt(r.get('wait_total_s'), '7.2f')}{fmt(r.get('wait_max_s'), '6.2f')}{fmt(p50(rp), '8.1f')}"
                     f"{fmt(p95(rp), '8.1f')}{fmt(p95(bp), '8.1f')}{fmt(r.get('invalid'), '8d')}{passed(r):>6}  "
                     f"{mb(r.get('terrain_rss_mb', {})):<12}{mb(r.get('planner_rss_mb', {})):<12}"
                     f"{r.get('error') or ended(r)}")
    lines.append(f"{'all':<6}{total['reached']:>5}/{total['runs']:<2}{fmt(total['goal_error_m'], '8.3f')}"
                 f"{fmt(total['distance_m'], '8.1f')}{fmt(total['duration_s'], '7.0f')}{total['walks']:>6}"
                 f"{fmt(total['waits_s']['total'], '7.2f')}{fmt(total['waits_s']['max'], '6.2f')}"
                 f"{fmt(total['replan_ms']['median'], '8.1f')}{fmt(total['replan_ms']['p95'], '8.1f')}"
                 f"{fmt(total['body_path_ms']['p95'], '8.1f')}{'':>14}  {mb(total['terrain_rss_mb']):<12}"
                 f"{mb(total['planner_rss_mb']):<12}")
    return lines


def passed(run: dict[str, Any]) -> str:
    """Waypoints passed of those given, from the navigation report (``-``: none given, or a tree without them)."""
    wp = run.get("waypoints") or {}
    given = len(wp.get("done", [])) + len(wp.get("remaining", [])) + len(wp.get("missed", []))
    return f"{len(wp.get('done', []))}/{given}" if given else "-"


def _body_path_brief(bp: dict[str, Any]) -> str:
    """The last body path the planner published, in a line: its status, why, and its corners (x, y)."""
    if not bp:
        return "none"
    pts = [p.get("position", [0, 0])[:2] for p in bp.get("path") or []]
    corners = " ".join(f"({x:.1f},{y:.1f})" for x, y in pts[:: max(1, len(pts) // 12)])
    return (f"{bp.get('status')} {bp.get('reason_code') or ''} {str(bp.get('reason') or '')[:80]} "
            f"known {bp.get('known_fraction')}: {corners}")


def ended(run: dict[str, Any]) -> str:
    """How a run's navigation ended, short: its state, why the goal was given up, its message."""
    why = f" ({run['unreachable']})" if run.get("unreachable") else ""
    return f"{run.get('state')}{why}: {run.get('message', '')}"[:90]


def parse_via(value: str) -> str:
    """A ``--via X,Y[,YAW]`` argument, checked here so a typo fails before any service starts."""
    parts = value.split(",")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"--via takes X,Y or X,Y,YAW, not {value!r}")
    try:
        [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--via takes numbers, not {value!r}") from None
    return value


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from common.sim.worlds import make_world
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--via", action="append", default=[], type=parse_via, metavar="X,Y[,YAW]",
                    help="a waypoint the walk passes through, in order (repeatable; footstep walk --via)")
    ap.add_argument("--goal", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                    help="walk to this goal instead of the trail's end (e.g. part of the way)")
    ap.add_argument("--set", default="default", help="planner parameter set (robot) to walk with")
    ap.add_argument("--speed", type=float, default=0.5, help="simulated step time / step_duration")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds one walk may take")
    ap.add_argument("--log-dir", default=None, help="keep each run's logs here (default: a temporary directory)")
    args = ap.parse_args(argv)

    stop_on_signals()
    logs = Path(args.log_dir or tempfile.mkdtemp(prefix="long-walk-logs-"))
    logs.mkdir(parents=True, exist_ok=True)
    tables = Path(tempfile.mkdtemp(prefix="long-walk-seed-"))
    seed_state(tables, Path(os.environ.get("FOOTSTEP_STATE_DIR", str(ROOT / "var"))))
    t_all = time.monotonic()
    runs: list[dict[str, Any]] = []
    try:
        warm_up(ROOT, tables)
        scans = scan_times()
        for k in range(1, args.runs + 1):
            print(f"# {SCENARIO} run {k}/{args.runs} ...", file=sys.stderr, flush=True)
            r = one_run(k, args, logs, tables)
            runs.append(r)
            print(f"#   reached {r['reached']}, error {fmt(r.get('goal_error_m'), '.3f')} m, walked "
                  f"{fmt(r.get('distance_m'), '.1f')} m, ends at {r.get('end_xy')}, "
                  f"{r.get('error') or r.get('message', '')}", file=sys.stderr, flush=True)
            if not r.get("reached"):
                for e in r.get("events", []):
                    print(f"#     event: {e}", file=sys.stderr, flush=True)
                print(f"#     last body path: {r.get('last_body_path')}", file=sys.stderr, flush=True)
            for f in r.get("faults", [])[:5]:
                print(f"#     {f}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("# interrupted: every process was stopped", file=sys.stderr)
        return 130
    finally:
        shutil.rmtree(tables, ignore_errors=True)
    total = summarise(runs)
    goal = " ".join(f"{v:g}" for v in (args.goal or make_world(SCENARIO).goal))
    print(header("long_walk.py", argv, f"checkout {ROOT}, set {args.set}, speed {args.speed}, goal {goal}, via "
                 f"{' '.join(args.via) or 'none'}, logs {logs}", t_all))
    print(f"# sim-sensor scan: flat {scans['flat']:.1f} ms, {SCENARIO} {scans[SCENARIO]:.1f} ms (median of 8, "
          "this process)")
    for line in table(runs, total):
        print(line)
    print(json.dumps(total))
    return 0


if __name__ == "__main__":
    sys.exit(main())
