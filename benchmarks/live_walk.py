"""The live loop, whole system: router, four services and the simulated sensor, walking courses to their goals.

    python benchmarks/live_walk.py [--json] [--runs 3] [--courses mixed,pitch_ramp,...] [--set default]
                                   [--checkout DIR] [--speed 0.5] [--timeout 300]
    python benchmarks/live_walk.py --perturb [--quick] ...   (benchmarks/live_walk_perturbed.py: landing noise,
                                   a late box, an unreachable goal)

Each run is one ``footstep demo --scenario COURSE`` (a fresh stack in a fresh state directory, seeded with the
step tables setup built; the checkout is warmed up once as setup does), whose goal lies beyond the first scan's
view: the robot plans as far as the map
reaches and replans while it walks. ``--checkout DIR`` runs another tree's demo (e.g. an export of an older
commit, to measure "before"); a demo that prints no JSON summary (older trees) is read from its text output,
and what that output does not say is left empty. Every process is stopped by its pid, on Ctrl-C too.

Columns: runs that reached the goal (feet centre within 0.05 m for the navigation demo; an older demo's own
verdict), the largest goal error, walks started, replans asked for while walking and what became of them,
the seconds the robot stood waiting for a replan, the replan times (the navigation demo: round trip of each
replan request; an older demo: the planning time it printed), the walk's duration (navigation: from the
first plan to the end; an older demo: its total) and the wall time of the whole demo process.
With --json the last line is
{"courses": {NAME: {"runs", "reached", "goal_error_m": {"max"}, "replans", "stitched", "refused", "failed",
"walks", "wait_s": {"total"}, "replan_ms": {"median", "p95"}, "duration_s"}}}.

A robot whose limits do not allow a course (no plan on the course's ground-truth map within ``--gt-budget``,
e.g. small_humanoid's 5 cm steps against the stairs) does not walk it: the table says why, and the JSON has
{"walkable": false, "why": ...} for it.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
COURSES = ("mixed", "pitch_ramp", "chevron_hurdle", "stairs", "stepping_stones")


def seed_state(state: Path, seed: Path) -> None:
    """The step tables setup built (content-keyed), so a fresh planner does not spend a minute building them."""
    src = seed / "planner" / "tables"
    if src.is_dir():
        shutil.copytree(src, state / "planner" / "tables", dirs_exist_ok=True)


@contextlib.contextmanager
def demo_state(checkout: Path, prefix: str) -> Iterator[Path]:
    """A throw-away state directory the demos of ``checkout`` start from: seeded with the step tables of this
    run's own state (``FOOTSTEP_STATE_DIR``, else ./var: ``seed_state``), warmed up (``warm_up``), removed after."""
    seed = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        seed_state(seed, Path(os.environ.get("FOOTSTEP_STATE_DIR", str(ROOT / "var"))))
        warm_up(checkout, seed)
        yield seed
    finally:
        shutil.rmtree(seed, ignore_errors=True)


def warm_up(checkout: Path, seed: Path) -> None:
    """What setup does for a checkout (``services.planner.precompile``: numba's cache and the step tables), so no
    run pays for compiling; a tree without it is left as it is."""
    if not (checkout / "services/planner/precompile.py").exists():
        return
    print(f"# warming up {checkout} (numba cache, step tables) ...", file=sys.stderr, flush=True)
    env = dict(os.environ, PYTHONPATH=str(checkout), FOOTSTEP_STATE_DIR=str(seed))
    subprocess.run([sys.executable, "-m", "services.planner.precompile"], cwd=str(checkout), env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900, check=False)


def parse_text(out: str) -> dict[str, Any]:
    """What an older demo's text output says about its run."""
    ends = re.search(r"robot ends at \(([-\d.]+), ([-\d.]+)\), ([\d.]+) m from the goal", out)
    total = re.search(r"total time ([\d.]+) s", out)
    replan_ms = [1000 * float(m) for m in re.findall(r"^\s+replan: .*? planned in ([\d.]+) s", out, re.M)]
    failed = len(re.findall(r"replanning failed", out))
    return {"reached": "footstep demo: reached the goal" in out,
            "goal_error_m": float(ends.group(3)) if ends else None,
            "replans": len(replan_ms) + failed, "stitched": len(re.findall(r"stitched a new plan", out)),
            "refused": len(re.findall(r"the new plan was refused", out)), "failed": failed,
            "walks": len(re.findall(r"^\s+walking: walk", out, re.M)), "wait_s": None,
            "replan_ms": replan_ms, "duration_s": float(total.group(1)) if total else None}


def stop(proc: subprocess.Popen, grace: float = 30.0) -> None:
    """Ctrl-C the demo (it stops what it started), then kill its process group if it lingers."""
    if proc.poll() is not None:
        return
    try:
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(5)
    except ProcessLookupError:
        pass


def run_demo(cmd: list[str], checkout: Path, state: Path, log: Path, timeout: float, label: str) -> str:
    """Run one demo process in ``state`` with ``checkout``'s code, its stderr and then its stdout in ``log``; its
    stdout (what it printed before ``timeout``, after which it is stopped)."""
    env = dict(os.environ, PYTHONPATH=str(checkout), FOOTSTEP_STATE_DIR=str(state))
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, cwd=str(state), env=env, stdout=subprocess.PIPE, stderr=fh, text=True,
                                start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop(proc)
            out = proc.stdout.read() if proc.stdout else ""
            print(f"  {label}: no end within {timeout:g} s", file=sys.stderr, flush=True)
        except BaseException:
            stop(proc)
            raise
        fh.write("\n--- stdout ---\n" + (out or ""))
    return out or ""


def last_json(out: str) -> dict[str, Any] | None:
    """The last line of ``out`` that is a JSON object (the demo's summary), or None."""
    for line in reversed(out.splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                pass
    return None


def one_run(checkout: Path, course: str, args: argparse.Namespace, log: Path, seed: Path) -> dict[str, Any]:
    state = Path(tempfile.mkdtemp(prefix=f"live-walk-{course}-"))
    seed_state(state, seed)
    cmd = [sys.executable, "-m", "common.apps.demo", "--scenario", course, "--rerun", "off",
           "--state-dir", str(state), "--speed", str(args.speed)]
    if args.set != "default":
        cmd += ["--parameter-set", args.set]
    cmd += [a for kv in args.step_control for a in ("--step-control", kv)]
    t0 = time.monotonic()
    out = run_demo(cmd + ["--json"] if (checkout / "common/walking/navigation.py").exists() else cmd, checkout, state,
                   log, args.timeout, course)
    res = last_json(out)
    if res is None:
        res = parse_text(out)
    res.setdefault("duration_s", time.monotonic() - t0)
    res["wall_s"] = time.monotonic() - t0
    shutil.rmtree(state, ignore_errors=True)
    return res


@functools.lru_cache(maxsize=4)
def _planner(set_name: str) -> Any:
    """A planner with ``set_name`` loaded, once per set for all the courses."""
    sys.path.insert(0, str(ROOT))
    from common.pluginlib.config import parameter_sets
    from services.planner.planner import Planner
    planner = Planner()
    planner.load(parameter_sets()[set_name])
    return planner


def ground_truth(course: str, set_name: str, budget: float) -> str | None:
    """Why ``set_name``'s robot cannot walk ``course`` at all (no plan from the start to the goal on the course's
    ground-truth map, with this tree's planner), or None when it can."""
    sys.path.insert(0, str(ROOT))
    from planning import build_map

    from common.model.messages import Feet, Pose, StepPlanRequest
    from common.pluginlib.config import parameter_sets
    from common.sim.worlds import make_world
    params = parameter_sets()[set_name]
    world = make_world(course)
    terrain = build_map(world, "truth")
    planner = _planner(set_name)
    start = Feet.from_pose(Pose.from_xyz_rpy(0.0, 0.0, 0.0), params.get_float("foot/separation", 0.2))
    res = planner.plan(StepPlanRequest(goal=Pose.from_xyz_rpy(*world.goal), start=start, max_planning_time=budget,
                                       first_solution_only=True), terrain)
    return None if res.ok else f"{res.status.value}: {res.message}"


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT))
    from benchmarks.stats import p50, p95

    def total(k: str) -> int:
        return int(sum(r.get(k) or 0 for r in runs))
    errs = [r["goal_error_m"] for r in runs if r.get("goal_error_m") is not None]
    waits = [r["wait_s"] for r in runs if r.get("wait_s") is not None]
    ms = [m for r in runs for m in (r.get("replan_ms") or [])]
    return {"walkable": True, "runs": len(runs), "reached": sum(1 for r in runs if r.get("reached")),
            "goal_error_m": {"max": max(errs) if errs else None},
            "replans": total("replans"), "stitched": total("stitched"), "refused": total("refused"),
            "failed": total("failed"), "skipped": total("skipped"), "walks": total("walks"),
            "wait_s": {"total": sum(waits) if waits else None, "max_run": max(waits) if waits else None},
            "replan_ms": {"median": p50(ms), "p95": p95(ms)},
            "duration_s": statistics.mean([r["duration_s"] for r in runs if r.get("duration_s") is not None] or [0]),
            "wall_s": statistics.mean([r["wall_s"] for r in runs if r.get("wall_s") is not None] or [0])}


def fmt(v: Any, spec: str) -> str:
    """``v`` formatted, or a dash as wide as the spec's width when there is no value."""
    if isinstance(v, (int, float)):
        return format(v, spec)
    width = re.match(r"\d*", spec).group(0)
    return "-".rjust(int(width)) if width else "-"


def stop_on_signals() -> None:
    """Ctrl-C and a kill raise KeyboardInterrupt, so every demo started is stopped (also when started in the
    background, where SIGINT is ignored)."""
    def interrupted(_sig: int, _frame: Any) -> None:
        raise KeyboardInterrupt
    signal.signal(signal.SIGINT, interrupted)
    signal.signal(signal.SIGTERM, interrupted)


def header(script: str, argv: list[str], details: str, t0: float) -> str:
    """The table's first line: the command as run, what it ran with, and the seconds since ``t0``."""
    cmd = f"python benchmarks/{script} " + " ".join(argv)
    return f"# {cmd.strip()}  ({details}, {time.monotonic() - t0:.0f} s)"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--perturb" in argv:  # the imperfect robot and changing world: benchmarks/live_walk_perturbed.py
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from live_walk_perturbed import main as perturbed
        return perturbed([a for a in argv if a != "--perturb"])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="end with one JSON line of the results")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--courses", default=",".join(COURSES))
    ap.add_argument("--set", default="default", help="planner parameter set (robot) to walk with")
    ap.add_argument("--checkout", default=str(ROOT), help="the tree whose demo runs (default: this one)")
    ap.add_argument("--speed", type=float, default=0.5, help="simulated step time / step_duration")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds one run may take")
    ap.add_argument("--gt-budget", type=float, default=5.0,
                    help="seconds a plan on a course's ground-truth map may take before the robot is taken to be "
                         "unable to walk it")
    ap.add_argument("--log-dir", default=None, help="keep each run's log here (default: a temporary directory)")
    ap.add_argument("--step-control", action="append", default=[], metavar="KEY=VALUE",
                    help="a step control setting for every demo (step_control/KEY), e.g. map_check=false")
    args = ap.parse_args(argv)

    stop_on_signals()
    checkout = Path(args.checkout).resolve()
    logs = Path(args.log_dir or tempfile.mkdtemp(prefix="live-walk-logs-"))
    logs.mkdir(parents=True, exist_ok=True)
    courses = [c for c in args.courses.split(",") if c]
    results: dict[str, Any] = {}
    t_all = time.monotonic()
    try:
        with demo_state(checkout, "live-walk-seed-") as seed:
            for course in courses:
                why = ground_truth(course, args.set, args.gt_budget)
                if why is not None:
                    print(f"# {course}: not walkable by {args.set} ({why[:160]})", file=sys.stderr, flush=True)
                    results[course] = {"walkable": False, "why": why}
                    continue
                runs = []
                for k in range(args.runs):
                    print(f"# {course} run {k + 1}/{args.runs} ...", file=sys.stderr, flush=True)
                    r = one_run(checkout, course, args, logs / f"{course}-{k + 1}.log", seed)
                    runs.append(r)
                    print(f"#   reached {r.get('reached')}, error {fmt(r.get('goal_error_m'), '.3f')} m, walks "
                          f"{r.get('walks')}, replans {r.get('replans')} (stitched {r.get('stitched')}, refused "
                          f"{r.get('refused')}, failed {r.get('failed')}), wait {fmt(r.get('wait_s'), '.2f')} s, "
                          f"{fmt(r.get('duration_s'), '.0f')} s", file=sys.stderr, flush=True)
                results[course] = summarise(runs)
    except KeyboardInterrupt:
        print("# interrupted: every demo was stopped", file=sys.stderr)
        return 130
    print(header("live_walk.py", argv, f"checkout {checkout}, set {args.set}, speed {args.speed}, logs {logs}", t_all))
    print(f"{'course':<16}{'reached':>8}{'err max':>9}{'walks':>6}{'replans':>8}{'stitch':>7}{'refuse':>7}"
          f"{'fail':>5}{'skip':>5}{'wait s':>7}{'rp med':>8}{'rp p95':>8}{'dur s':>7}{'wall s':>7}")
    for name, r in results.items():
        if not r.get("walkable", True):
            why = r["why"]
            print(f"{name:<16}  beyond {args.set}'s limits: {why[why.find('on the direct route'):][:90]}")
            continue
        print(f"{name:<16}{r['reached']:>5}/{r['runs']:<2}{fmt(r['goal_error_m']['max'], '9.3f')}{r['walks']:>6}"
              f"{r['replans']:>8}{r['stitched']:>7}{r['refused']:>7}{r['failed']:>5}{r['skipped']:>5}"
              f"{fmt(r['wait_s']['total'], '7.2f')}{fmt(r['replan_ms']['median'], '8.1f')}"
              f"{fmt(r['replan_ms']['p95'], '8.1f')}{fmt(r['duration_s'], '7.0f')}{fmt(r['wall_s'], '7.0f')}")
    if args.json:
        print(json.dumps({"courses": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
