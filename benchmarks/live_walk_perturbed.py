"""The live loop with an imperfect robot and a changing world: landing noise, a landing bias, a late box, an
unreachable goal, each through the real services and the simulated sensor, judged against the ground truth.

    python benchmarks/live_walk_perturbed.py [--quick] [--seeds 1,2,3] [--cases mixed_noise_1cm,...]
                                             [--set default] [--speed 0.5] [--timeout 300] [--log-dir DIR]
    python benchmarks/live_walk.py --perturb ...   (the same)

Each run is one ``footstep demo`` (``live_walk.run_demo``: a fresh stack and state directory) with the case's
``--sim`` settings (step control's ``simulation/landing/*``) and ``--seed``, watched from outside over Zenoh: every
change of ``robot/feet`` is a landing (the feet the robot reports: its actual feet where step control has them,
else the planned ones), ``step_control/feedback`` gives the holds and, where it carries them, each step's planned
and actual pose, ``step_control/navigation`` the moment the navigation ended. The sim sensor's log says when a
late box appeared and where. ``walk_judge`` then judges every landing on the true terrain as it was then.
With ``--log-dir``, each run's observed feet and feedback are kept in its ``observed.jsonl``.

Columns: runs that reached the goal (the reported feet's centre within 0.05 m), the largest goal error, landings
the true terrain rejects and landings on a late box (summed over the runs), the longest hold (the robot paused
mid-walk, or the navigation's longest wait for a replan), replans asked for / stitched / refused, the longest
time from the last landing to the navigation's end when the goal was not reached, whether step control took the
case's ``simulation`` settings (a step control without them walks unperturbed: the row says ``no``), the
largest landing error step control reported (``-``: it reports none), and why the goal was given up. Each run's
line on stderr (and the JSON's ``longest_hold``) says what its longest hold was: the step, the kinds it went
through (``PAUSED``: the navigation stood the robot for a replan; ``landing``, ``map``, ``map_check``: step
control held the step) and the first reason given.
The last line is {"cases": {NAME: {"runs", "reached", "goal_error_m": {"max"}, "invalid_steps_executed",
"steps_on_obstacle", "held_s": {"max"}, "replans", "stitched", "refused", "give_up_s", ...}}}.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from live_walk import demo_state, fmt, header, last_json, run_demo, seed_state, stop_on_signals
from walk_judge import Appearance, Landing, Limits, judge_walk

GOAL_TOLERANCE = 0.05  # m: NavigationSettings.goal_tolerance
FINAL_STATES = ("REACHED", "FAILED", "STOPPED")
DEG = math.pi / 180.0


@dataclass(frozen=True)
class Case:
    """A scenario and the simulated robot's imperfections (``simulation/*`` of step control's set)."""

    scenario: str
    simulation: dict[str, Any] = field(default_factory=dict)


CASES: dict[str, Case] = {
    "mixed_noise_1cm": Case("mixed", {"landing/sigma": [0.01, round(2 * DEG, 5), 0.0]}),
    "mixed_noise_2cm": Case("mixed", {"landing/sigma": [0.02, round(4 * DEG, 5), 0.0]}),
    "stairs_noise_1cm": Case("stairs", {"landing/sigma": [0.01, round(2 * DEG, 5), 0.0]}),
    "stairs_noise_2cm": Case("stairs", {"landing/sigma": [0.02, round(4 * DEG, 5), 0.0]}),
    "flat_bias_1cm": Case("flat", {"landing/bias": [0.0, 0.01, 0.0, 0.0]}),
    "flat_late_box": Case("flat_late_box"),
    "mixed_late_box": Case("mixed_late_box"),
    "unreachable_pen": Case("pen_goal"),
}
QUICK = ("mixed_noise_1cm", "flat_late_box", "unreachable_pen")


# ------------------------------------------------------------------------------------------------ pure parts

def _foot_vector(foot: dict[str, Any]) -> tuple[float, ...]:
    p, q = foot["pose"]["position"], foot["pose"]["orientation"]
    return (float(p[0]), float(p[1]), float(p[2]), float(q[2]), float(q[3]))


def landings_from_feet(samples: list[tuple[float, dict[str, Any]]], tol: float = 1e-4) -> list[Landing]:
    """The landings in a stream of ``robot/feet`` messages (time, feet): a foot whose pose changed landed there.
    Numbered from 1 in order, as the sim sensor counts the steps that trigger a late box."""
    out: list[Landing] = []
    prev: dict[str, Any] | None = None
    for t, feet in samples:
        if prev is not None:
            for leg in ("left", "right"):
                a, b = _foot_vector(prev[leg]), _foot_vector(feet[leg])
                if max(abs(x - y) for x, y in zip(a, b)) > tol:
                    out.append(Landing.from_foot(dict(feet[leg], leg=leg), len(out) + 1, t))
        prev = feet
    return out


def held_max(feedback: list[tuple[float, dict[str, Any]]], end: float | None = None) -> float:
    """The longest stretch a walk stood held: paused, or holding at a step (a ``hold``/``holding``/``held`` flag),
    from the feedback messages' arrival times."""
    longest, since = 0.0, None
    for t, fb in feedback:
        held = fb.get("state") == "PAUSED" or any(bool(fb.get(k)) for k in ("hold", "holding", "held"))
        if held and since is None:
            since = t
        elif not held and since is not None:
            longest, since = max(longest, t - since), None
    if since is not None and end is not None:
        longest = max(longest, end - since)
    return longest


def longest_hold(feedback: list[tuple[float, dict[str, Any]]], end: float | None = None) -> str:
    """What the longest stretch ``held_max`` measures was: its length, the step and the kinds it went through
    (``PAUSED``: the navigation stood the robot for a replan; ``landing``/``map``/``map_check``: step control's
    hold) and the first reason given; empty when the walk never stood."""
    best, cur = None, None
    for t, fb in feedback:
        hold = fb.get("hold") if isinstance(fb.get("hold"), dict) else None
        paused = fb.get("state") == "PAUSED"
        if paused or hold:
            kind = "PAUSED" if paused else str(hold.get("kind", "hold"))
            if cur is None:
                why = str(hold.get("reason", "")) if hold else str(fb.get("message", ""))
                cur = [t, t, [kind], why, int(fb.get("last_performed", -1))]
            elif cur[2][-1] != kind:
                cur[2].append(kind)
            cur[1] = t
        elif cur is not None:
            cur[1] = t
            best = cur if best is None or cur[1] - cur[0] > best[1] - best[0] else best
            cur = None
    if cur is not None:
        cur[1] = end if end is not None else cur[1]
        best = cur if best is None or cur[1] - cur[0] > best[1] - best[0] else best
    if best is None:
        return ""
    return f"{best[1] - best[0]:.2f} s after step {best[4]}: {'>'.join(best[2])} ({best[3][:160]})"


def landing_errors(feedback: list[tuple[float, dict[str, Any]]]) -> list[float]:
    """Per step, the horizontal distance between its planned and its actual landing, from the feedback's
    ``landings`` (``planned``, ``actual``: poses); empty for a step control that reports no landed pose."""
    seen: dict[tuple[str, int], float] = {}
    for _, fb in feedback:
        for s in fb.get("landings") or []:
            plan, act = s.get("planned"), s.get("actual")
            if not s.get("reported", True) or not isinstance(plan, dict) or not isinstance(act, dict):
                continue
            a, b = plan.get("position"), act.get("position")
            if a and b:
                seen[(str(fb.get("walk_id", "")), int(s.get("index", -1)))] = math.hypot(a[0] - b[0], a[1] - b[1])
    return list(seen.values())


def appearances(sensor_log: str) -> list[Appearance]:
    """The late boxes the sim sensor's log says appeared (``sim-sensor: appeared {json}`` lines)."""
    out = []
    for line in sensor_log.splitlines():
        if line.startswith("sim-sensor: appeared "):
            out.append(Appearance.from_event(json.loads(line.split("appeared ", 1)[1])))
    return out


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """A case's row: counts summed over its runs, the worst error, hold and give-up time."""
    def total(k: str) -> int:
        return int(sum(r.get(k) or 0 for r in runs))

    def worst(k: str) -> float | None:
        vals = [r[k] for r in runs if r.get(k) is not None]
        return max(vals) if vals else None
    errors = [e for r in runs for e in r.get("landing_errors", [])]
    return {"runs": len(runs), "reached": sum(1 for r in runs if r.get("reached")),
            "goal_error_m": {"max": worst("goal_error_m")},
            "invalid_steps_executed": total("invalid"), "steps_on_obstacle": total("on_obstacle"),
            "held_s": {"max": worst("held_s")}, "replans": total("replans"), "stitched": total("stitched"),
            "refused": total("refused"), "give_up_s": worst("give_up_s"),
            "landings": total("landings"), "perturbation_applied": all(r.get("applied", True) for r in runs),
            "landing_error_m": {"max": max(errors) if errors else None},
            "unreachable": sorted({r["unreachable"] for r in runs if r.get("unreachable")}),
            "longest_hold": max((r for r in runs if r.get("longest_hold")), default={},
                                key=lambda r: r.get("held_s") or 0.0).get("longest_hold", ""),
            "faults": [f for r in runs for f in r.get("faults", [])][:20]}


# ------------------------------------------------------------------------------------------------ watching

class Observer:
    """Watches one demo from outside over Zenoh: robot/feet, step control's feedback, the navigation's progress."""

    def __init__(self, endpoint: str, namespace: str = "footstep"):
        self.endpoint = endpoint
        self.ns = namespace
        self.feet: list[tuple[float, dict[str, Any]]] = []
        self.feedback: list[tuple[float, dict[str, Any]]] = []
        self.nav_first: float | None = None
        self.nav_end: float | None = None
        self.nav_messages: list[str] = []  # the navigation's messages, as its progress said them
        self._session: Any = None
        self._subs: list[Any] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        from common.runtime.zenoh_session import open_session, session_options
        try:
            session = open_session(session_options(connect=self.endpoint, mode="client", namespace=self.ns,
                                                   connect_timeout=60.0), notice=lambda _m: None)
        except Exception as e:  # no router: the run is judged from what the demo printed
            print(f"#   observer: {e}", file=sys.stderr, flush=True)
            return
        if self._stop.is_set():
            session.close()
            return
        self._session = session
        self._subs = [session.declare_subscriber(f"{self.ns}/{key}", cb)
                      for key, cb in (("robot/feet", self._on_feet), ("step_control/feedback", self._on_feedback),
                                      ("step_control/navigation", self._on_navigation))]

    @staticmethod
    def _decode(sample: Any) -> Any:
        """The sample's message; None for one that does not decode (a torn or foreign sample is ignored)."""
        from common.model import codec
        try:
            return codec.decode(sample.payload.to_bytes(), str(sample.encoding))[0]
        except Exception:
            return None

    def _on_feet(self, sample: Any) -> None:
        try:
            obj = self._decode(sample)
            feet = obj.get("feet", obj)
            _ = (feet["left"]["pose"], feet["right"]["pose"])
        except Exception:
            return
        with self._lock:
            self.feet.append((time.monotonic(), feet))

    def _on_feedback(self, sample: Any) -> None:
        fb = self._decode(sample)
        if isinstance(fb, dict):
            with self._lock:
                self.feedback.append((time.monotonic(), fb))

    def _on_navigation(self, sample: Any) -> None:
        progress = self._decode(sample)
        if progress is None:
            return
        now = time.monotonic()
        with self._lock:
            if self.nav_first is None:
                self.nav_first = now
            msg = progress.get("message") if isinstance(progress, dict) else None
            if msg and (not self.nav_messages or self.nav_messages[-1] != msg):
                self.nav_messages = (self.nav_messages + [str(msg)])[-20:]
            if isinstance(progress, dict) and progress.get("state") in FINAL_STATES and self.nav_end is None:
                self.nav_end = now

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        if self._session is not None:
            try:
                self._session.close()
            except Exception:
                pass


# ------------------------------------------------------------------------------------------------ running

def one_run(checkout: Path, name: str, case: Case, seed: int, args: argparse.Namespace, logs: Path,
            tables: Path) -> dict[str, Any]:
    """One demo of the case with this seed, watched and judged."""
    from common.pluginlib.config import parameter_sets
    from common.runtime.router import free_port
    from common.sim.worlds import make_world
    state = Path(tempfile.mkdtemp(prefix=f"perturbed-{name}-"))
    seed_state(state, tables)
    run_logs = logs / f"{name}-{seed}"
    run_logs.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "common.apps.demo", "--scenario", case.scenario, "--rerun", "off", "--json",
           "--state-dir", str(state), "--speed", str(args.speed), "--listen", endpoint, "--log-dir", str(run_logs),
           "--seed", str(seed)]
    cmd += [a for k, v in case.simulation.items() for a in ("--sim", f"{k}={json.dumps(v)}")]
    if args.set != "default":
        cmd += ["--parameter-set", args.set]
    observer = Observer(endpoint)
    observer.start()
    t0 = time.monotonic()
    try:
        out = run_demo(cmd, checkout, state, run_logs / "demo.log", args.timeout, f"{name} seed {seed}")
    finally:
        end = time.monotonic()
        observer.close()
    rep = last_json(out) or {}
    sensor = run_logs / "sim_sensor.log"
    world = make_world(case.scenario)
    landings = landings_from_feet(observer.feet)
    judged = judge_walk(world, landings, appearances(sensor.read_text() if sensor.exists() else ""),
                        Limits.from_params(parameter_sets()[args.set]))
    gx, gy = world.goal[0], world.goal[1]
    if observer.feet:
        last = observer.feet[-1][1]
        cx = 0.5 * (last["left"]["pose"]["position"][0] + last["right"]["pose"]["position"][0])
        cy = 0.5 * (last["left"]["pose"]["position"][1] + last["right"]["pose"]["position"][1])
        error = math.hypot(cx - gx, cy - gy)
    else:
        error = rep.get("goal_error_m")
    reached = error is not None and error <= GOAL_TOLERANCE
    give_up = None
    if not reached and observer.nav_end is not None:
        since = landings[-1].t if landings else observer.nav_first
        give_up = observer.nav_end - since if since is not None else None
    shutil.rmtree(state, ignore_errors=True)
    with open(run_logs / "observed.jsonl", "w") as f:
        for t, feet in observer.feet:
            f.write(json.dumps({"t": t - t0, "feet": feet}) + "\n")
        for t, fb in observer.feedback:
            f.write(json.dumps({"t": t - t0, "feedback": fb}) + "\n")
    return {"reached": reached, "goal_error_m": error, "landings": judged["landings"], "invalid": judged["invalid"],
            "on_obstacle": judged["on_obstacle"], "faults": judged["faults"],
            "held_s": max(held_max(observer.feedback, observer.nav_end or end), float(rep.get("max_wait_s") or 0.0)),
            "replans": rep.get("replans"), "stitched": rep.get("stitched"), "refused": rep.get("refused"),
            "give_up_s": give_up, "unreachable": rep.get("unreachable", ""),
            "applied": not case.simulation or bool((rep.get("simulation") or {}).get("applied")),
            "landing_errors": landing_errors(observer.feedback), "wall_s": end - t0,
            "longest_hold": longest_hold(observer.feedback, observer.nav_end or end)}


def table(results: dict[str, dict[str, Any]]) -> list[str]:
    """The printed table, one row per case."""
    lines = [f"{'case':<18}{'reached':>8}{'err max':>8}{'invalid':>8}{'on box':>7}{'held s':>7}{'replans':>8}"
             f"{'stitch':>7}{'refuse':>7}{'give-up':>8}{'applied':>8}{'land err':>9}  why"]
    for name, r in results.items():
        lines.append(f"{name:<18}{r['reached']:>5}/{r['runs']:<2}{fmt(r['goal_error_m']['max'], '8.3f')}"
                     f"{r['invalid_steps_executed']:>8}{r['steps_on_obstacle']:>7}{fmt(r['held_s']['max'], '7.2f')}"
                     f"{r['replans']:>8}{r['stitched']:>7}{r['refused']:>7}{fmt(r['give_up_s'], '8.2f')}"
                     f"{'yes' if r['perturbation_applied'] else 'no':>8}{fmt(r['landing_error_m']['max'], '9.3f')}"
                     f"  {','.join(r['unreachable'])}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"one seed, cases {', '.join(QUICK)} (a smoke test)")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--set", default="default", help="planner parameter set (robot) to walk with")
    ap.add_argument("--checkout", default=str(ROOT), help="the tree whose demo runs (default: this one)")
    ap.add_argument("--speed", type=float, default=0.5, help="simulated step time / step_duration")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds one run may take")
    ap.add_argument("--log-dir", default=None, help="keep each run's logs here (default: a temporary directory)")
    args = ap.parse_args(argv)
    names = list(QUICK) if args.quick else [c for c in args.cases.split(",") if c]
    seeds = [int(s) for s in args.seeds.split(",") if s][:1 if args.quick else None]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")

    stop_on_signals()
    checkout = Path(args.checkout).resolve()
    logs = Path(args.log_dir or tempfile.mkdtemp(prefix="perturbed-logs-"))
    logs.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    t_all = time.monotonic()
    try:
        with demo_state(checkout, "perturbed-seed-") as tables:
            for name in names:
                runs = []
                for seed in seeds:
                    print(f"# {name} seed {seed} ...", file=sys.stderr, flush=True)
                    r = one_run(checkout, name, CASES[name], seed, args, logs, tables)
                    runs.append(r)
                    print(f"#   reached {r['reached']}, error {fmt(r['goal_error_m'], '.3f')} m, {r['landings']} landings, "
                          f"invalid {r['invalid']}, on box {r['on_obstacle']}, held {fmt(r['held_s'], '.2f')} s, "
                          f"give-up {fmt(r['give_up_s'], '.2f')} s {r['unreachable']}", file=sys.stderr, flush=True)
                    if r["longest_hold"]:
                        print(f"#     longest hold {r['longest_hold']}", file=sys.stderr, flush=True)
                    for f in r["faults"][:5]:
                        print(f"#     {f}", file=sys.stderr, flush=True)
                results[name] = summarise(runs)
    except KeyboardInterrupt:
        print("# interrupted: every demo was stopped", file=sys.stderr)
        return 130
    print(header("live_walk_perturbed.py", argv if argv is not None else sys.argv[1:],
                 f"checkout {checkout}, set {args.set}, speed {args.speed}, seeds {','.join(map(str, seeds))}, "
                 f"logs {logs}", t_all))
    for line in table(results):
        print(line)
    print(json.dumps({"cases": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
