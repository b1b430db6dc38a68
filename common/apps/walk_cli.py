"""``footstep walk [PLAN.json | [--via X,Y[,YAW] ...] --goal X Y YAW [--once]]``: walk to a goal (navigating) or
walk a plan.

``--goal`` navigates (``common.walking.navigation``): it plans as far as the map reaches, replans while walking
as the map grows and stitches every replan in, until the robot stands at the goal; a line shows the replans,
waits and the distance still to go. Each ``--via`` is a waypoint the walk passes through on the way, in order,
without stopping (one it cannot reach is reported missed, with the reason, and the walk goes on). ``--once``
plans one time and walks that plan. A PLAN.json is walked as is.
Ctrl-C while walking asks what to do: pause, stop, emergency stop, keep watching, or leave the robot walking.
Without a terminal to ask on, Ctrl-C stops the walk (the step in flight finishes) and exits 130.
"""
from __future__ import annotations

import json
import queue
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from common.apps.client_cli import EXIT_FAILED, EXIT_OK, CommandFailed, Context, client_command, wait_interruptibly
from common.apps.plan_cli import (
    FirstOpt,
    GoalOpt,
    ParamsOpt,
    PlanModeOpt,
    SeparationOpt,
    StartOpt,
    TimeOpt,
    YawDegOpt,
    build_request,
    request_plan,
    summary,
)

#: Exit code of a walk that ended because someone stopped it.
EXIT_STOPPED = 3
#: step_control publishes feedback at least once a second; this much silence means it is gone.
SILENCE_LIMIT = 10.0
ENDED = ("FINISHED", "FAILED")


def load_plan(path: str) -> dict[str, Any]:
    """A StepPlan from a file: the plan itself, or a StepPlanResult (``footstep plan --json`` output)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise CommandFailed("INVALID_REQUEST", f"cannot read a plan from {path}: {e}", exit_code=2) from None
    plan = doc.get("plan", doc) if isinstance(doc, dict) else None
    if not isinstance(plan, dict) or not plan.get("steps"):
        raise CommandFailed("INVALID_REQUEST", f"{path} holds no plan with steps", exit_code=2)
    return plan


class Follower:
    """The feedback of one walk, from ``{ns}/step_control/feedback``, handed to the waiting thread."""

    def __init__(self, cx: Context):
        from common.model import codec
        self.items: queue.Queue[dict[str, Any]] = queue.Queue(maxsize=256)

        def on_sample(s: Any) -> None:
            try:
                fb, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
            except codec.DecodeError:
                return
            try:
                self.items.put_nowait(fb)
            except queue.Full:  # the reader is behind: the newest counts, drop the oldest
                try:
                    self.items.get_nowait()
                    self.items.put_nowait(fb)
                except (queue.Empty, queue.Full):
                    pass

        self.sub = cx.session.declare_subscriber(cx.client.key("step_control/feedback"), on_sample)

    def next(self, timeout: float) -> dict[str, Any] | None:
        try:
            return self.items.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:
            pass


class WalkView:
    """Progress for people on stderr: a rich bar on a terminal, one line per performed step otherwise."""

    def __init__(self, total: int, first: int, quiet: bool):
        self.total, self.first, self.quiet = total, first, quiet
        self.tty = sys.stderr.isatty()
        self.last: tuple[Any, ...] = ()
        self.bar = None
        if self.tty and not quiet:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
            self.bar = Progress(TextColumn("walking"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
                                TimeElapsedColumn(), console=Console(stderr=True), transient=False)
            self.task = self.bar.add_task("", total=total)
            self.bar.start()

    def show(self, fb: dict[str, Any]) -> None:
        if self.quiet:
            return
        done = max(0, min(self.total, int(fb.get("last_performed", -1)) - self.first + 1))
        note = fb.get("state", "")
        if fb.get("pause_requested"):
            note += " (pause requested)"
        if fb.get("stop_requested"):
            note += " (stop requested)"
        times = time_to_go(fb)
        key = (done, note) if self.bar is None else (done, note, times)
        if key == self.last:
            return
        self.last = key
        if self.bar is not None:
            self.bar.update(self.task, completed=done, description=f"{note}  {times}" if times else note)
        else:
            print(f"walk {fb.get('walk_id')}: {done}/{self.total} steps performed, {note}"
                  + (f", {times}" if times else ""), file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def time_to_go(fb: dict[str, Any]) -> str:
    """The feedback's time to the goal for people: ``~7.5 s to the goal, 4.1 s to go`` (empty when not told)."""
    t = fb.get("timing") or {}
    if "remaining_s" not in t:
        return ""
    return f"~{t.get('estimated_total_s', 0.0):.1f} s to the goal, {t['remaining_s']:.1f} s to go"


def follow(cx: Context, walk_id: int, total: int, first: int, walk_timeout: float | None) -> dict[str, Any]:
    """Wait for walk ``walk_id`` to end (FINISHED or FAILED); its last feedback."""
    follower: Follower = cx.extra["follower"]
    view = WalkView(total, first, quiet=cx.json)
    deadline = time.monotonic() + walk_timeout if walk_timeout else None
    last_heard = time.monotonic()
    fb: dict[str, Any] = cx.extra.get("feedback", {})
    try:
        while True:
            got = follower.next(0.5)
            now = time.monotonic()
            if got is not None:
                last_heard = now
                if got.get("walk_id") != walk_id:
                    if int(got.get("walk_id", 0)) > walk_id:
                        raise CommandFailed("CONFLICT", f"another walk ({got.get('walk_id')}) replaced walk {walk_id}")
                    continue
                fb = got
                cx.extra["feedback"] = fb
                view.show(fb)
                if fb.get("state") in ENDED:
                    return fb
            if now - last_heard > SILENCE_LIMIT:
                raise CommandFailed("TIMEOUT", f"no feedback from step_control for {SILENCE_LIMIT:g} s (is it up?)")
            if deadline is not None and now > deadline:
                raise CommandFailed("TIMEOUT", f"walk {walk_id} did not end within {walk_timeout:g} s "
                                               "(it goes on; footstep stop ends it)")
    finally:
        view.close()


def ask(cx: Context) -> bool:
    """Ctrl-C during a walk: what now? True keeps following the walk."""
    live = cx.extra.get("latest_feedback")
    fb = (live() if live is not None else None) or cx.extra.get("feedback") or {}
    if "walk_id" not in cx.extra:  # still planning or sending: nothing walks yet
        from common.apps.plan_cli import _cancel_on_interrupt
        return _cancel_on_interrupt(cx)
    if not sys.stdin.isatty():
        cx.extra["interrupt"] = "stop"
        _send(cx, "stop")
        return False
    paused = fb.get("state") == "PAUSED"
    choices = {"p": "pause", "s": "stop", "e": "emergency_stop", "c": "continue", "d": "detach"}
    if paused:
        choices["r"] = "resume"
    print("\nwalk interrupted: [p]ause, [s]top, [e]mergency stop, " + ("[r]esume, " if paused else "")
          + "[c]ontinue watching, [d]etach (the robot walks on)? ", end="", file=sys.stderr, flush=True)
    answer = (sys.stdin.readline() or "d").strip().lower()[:1] or "c"
    action = choices.get(answer, "continue")
    if action == "continue":
        return True
    if action == "detach":
        return False
    _send(cx, action)
    return True


def _send(cx: Context, command: str) -> None:
    from common.model.errors import ServiceError
    try:
        reply = wait_interruptibly(lambda: cx.client.request("step_control/command", {"command": command},
                                                             timeout=3.0))
    except ServiceError as e:
        print(f"{command.replace('_', ' ')}: {e.message} ({e.code.value})", file=sys.stderr, flush=True)
        return
    print(f"{command.replace('_', ' ')}: step_control is {reply.get('state')}", file=sys.stderr, flush=True)


def parse_via(texts: list[str] | None, yaw_deg: bool = False) -> list[tuple[float, float, float | None]]:
    """The ``--via X,Y[,YAW]`` waypoints (YAW in radians, degrees with ``yaw_deg``; None when not given); a
    CommandFailed (exit 2) naming the one that is not two or three numbers."""
    import math
    out: list[tuple[float, float, float | None]] = []
    for k, text in enumerate(texts or []):
        parts = [p.strip() for p in text.split(",")]
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            nums = []
        if len(nums) not in (2, 3) or not all(math.isfinite(v) for v in nums):
            raise CommandFailed("INVALID_REQUEST", f"--via {text!r} (waypoint {k}) is not X,Y or X,Y,YAW: two or "
                                "three numbers separated by commas, no spaces (e.g. --via 2,1 --via 4,0,1.57)",
                                exit_code=2)
        yaw = (math.radians(nums[2]) if yaw_deg else nums[2]) if len(nums) == 3 else None
        out.append((nums[0], nums[1], yaw))
    return out


def navigate(cx: Context, goal: Any, *, yaw_deg: bool = False, plan_mode: str = "3d", time_budget: float = 2.0,
             walk_timeout: float | None = None, via: list[str] | None = None) -> tuple[dict[str, Any], int]:
    """Walk through the ``via`` waypoints to ``goal`` with the navigation library; its report, and the exit code."""
    import math

    from common.model.messages import Pose
    from common.walking.navigation import NavigationSettings, Navigator
    from common.walking.waypoints import waypoint_poses
    from common.walking.zenoh_link import ZenohNavigationLink

    gx, gy, gyaw = goal
    pose = Pose.from_xyz_rpy(float(gx), float(gy), 0.0, yaw=math.radians(gyaw) if yaw_deg else float(gyaw))
    waypoints = waypoint_poses(parse_via(via, yaw_deg), pose)
    settings = NavigationSettings(mode=plan_mode, first_budget=time_budget)
    if walk_timeout:
        settings.timeout = float(walk_timeout)
    link = ZenohNavigationLink(cx.session, cx.namespace)
    cx.extra["latest_feedback"] = link.latest_feedback
    last_line = [0.0, ""]
    nav: Navigator

    def on_progress(rep: Any) -> None:
        if rep.walk_id >= 0:
            cx.extra["walk_id"] = rep.walk_id
            cx.extra["feedback"] = dict(nav.fb)
        times = time_to_go(nav.fb) if rep.walk_id >= 0 else ""
        line = rep.line() + (f"; this walk {times}" if times else "")
        now = time.monotonic()
        if line != last_line[1] and now - last_line[0] >= 1.0:
            last_line[:] = [now, line]
            cx.say(line)

    nav = Navigator(link, settings, say=lambda m: cx.say(f"  {m}"), on_progress=on_progress)
    try:
        rep = nav.walk_to(pose, cx.stop, waypoints)
    finally:
        link.close()
    nav_out = rep.to_dict()
    fb = nav.fb
    out = {k: fb.get(k) for k in ("walk_id", "plan_id", "state", "last_performed", "error_code", "message")}
    out["stopped"] = bool(fb.get("stopped"))
    out["timing"] = dict(fb.get("timing") or {})
    out["steps"] = (max(nav.steps) - min(nav.steps) + 1) if nav.steps else 0
    out["navigation"] = nav_out
    if not cx.json:
        print(f"{rep.state}: {rep.line()}; {rep.walks} walk(s), ends "
              + (f"{rep.goal_error_m:.3f} m from the goal" if rep.goal_error_m is not None else "where unknown"))
        for m in (rep.waypoints or {}).get("missed", []):
            print(f"  waypoint {m['index']} missed ({m['reason_code']}): {m['reason']}")
    if rep.reached:
        return out, EXIT_OK
    if fb.get("state") == "FAILED":
        return out, EXIT_FAILED
    if fb.get("stopped") or rep.state == "STOPPED":
        return out, EXIT_STOPPED
    return out, EXIT_FAILED


def _check(plan_file: str | None = None, goal: Any = None, plan_mode: str = "3d", once: bool = False,
           start: Any = None, params: str = "", separation: Any = None, first: bool = False,
           via: list[str] | None = None, **_: Any) -> None:
    if (plan_file is None) == (goal is None):
        raise CommandFailed("INVALID_REQUEST", "give either PLAN.json or --goal X Y YAW", exit_code=2)
    if via and (goal is None or once):
        raise CommandFailed("INVALID_REQUEST", "--via needs --goal X Y YAW and navigation (not --once, not a "
                            "PLAN.json): the waypoints lie on the way to the goal", exit_code=2)
    parse_via(via)
    if goal is not None and not once and (start is not None or params or separation is not None or first):
        raise CommandFailed("INVALID_REQUEST", "--start, --params, --separation and --first plan one time: add "
                            "--once (navigation plans from the robot's feet with the planner's active set)",
                            exit_code=2)
    if plan_file is not None:
        load_plan(plan_file)
    if plan_mode not in ("3d", "2d"):
        raise CommandFailed("INVALID_REQUEST", f"--plan-mode must be 3d or 2d, not {plan_mode!r}", exit_code=2)


@client_command("walk", on_interrupt=ask, check=_check)
def walk(cx: Context,
         plan_file: Annotated[str | None, typer.Argument(metavar="[PLAN.json]",
                                                            help="a plan (or `footstep plan --json` output)")] = None,
         goal: GoalOpt = None, start: StartOpt = None, yaw_deg: YawDegOpt = False, separation: SeparationOpt = None,
         params: ParamsOpt = "", time_budget: TimeOpt = 2.0, first: FirstOpt = False, plan_mode: PlanModeOpt = "3d",
         walk_timeout: Annotated[float | None, typer.Option(
             "--walk-timeout", metavar="S", min=0.1, help="give up following after S seconds (the walk goes on)")]
         = None,
         once: Annotated[bool, typer.Option(
             "--once", help="with --goal: plan one time and walk that plan (no replanning)")] = False,
         via: Annotated[list[str] | None, typer.Option(
             "--via", metavar="X,Y[,YAW]",
             help="a waypoint on the way to --goal (m, m, rad; degrees with --yaw-deg); repeat for more, passed in "
                  "the order given, without stopping. Without YAW it faces the next waypoint (or the goal)")] = None
         ) -> tuple[dict[str, Any], int]:
    """Walk to a goal, through --via waypoints, replanning as the map grows (--once: plan one time), or walk a
    saved plan."""
    out: dict[str, Any] = {}
    if plan_file is None and not once:
        return navigate(cx, goal, yaw_deg=yaw_deg, plan_mode=plan_mode, time_budget=time_budget,
                        walk_timeout=walk_timeout, via=via)
    if plan_file is not None:
        plan = load_plan(plan_file)
    else:
        req = build_request(goal, start, yaw_deg=yaw_deg, separation=separation, params=params,
                            time_budget=time_budget, first=first, plan_mode=plan_mode)
        result = request_plan(cx, req)
        plan = result["plan"]
        cx.say(summary(result))
        out["planning"] = {"request_id": req.id, **{k: result.get("stats", {}).get(k)
                                                     for k in ("planning_time", "expansions")}}
    cx.extra["follower"] = Follower(cx)  # before execute, so no feedback of the new walk is missed
    try:
        reply = cx.client.request("step_control/execute", {"plan": plan}, timeout=10.0)
        walk_id = int(reply["walk_id"])
        cx.extra["walk_id"] = walk_id
        total = len(plan["steps"])
        first_index = int(plan["steps"][0]["index"])
        cx.extra["feedback"] = reply.get("feedback", {})
        planned = float(plan.get("total_duration") or 0.0)
        cx.say(f"walk {walk_id}: {'stitched into the running walk' if reply.get('stitched') else 'started'}, "
               f"{total} steps {first_index}..{plan['steps'][-1]['index']}"
               + (f", planned to take {planned:.1f} s" if planned > 0 else ""))
        fb = follow(cx, walk_id, total, first_index, walk_timeout)
    finally:
        cx.extra["follower"].close()
    out.update({k: fb.get(k) for k in ("walk_id", "plan_id", "state", "stopped", "last_performed", "error_code",
                                       "message")})
    out["steps"] = total
    out["planned_duration_s"] = float(plan.get("total_duration") or 0.0)
    out["timing"] = dict(fb.get("timing") or {})
    if fb.get("state") == "FAILED":
        code = EXIT_FAILED
        cx.say(f"walk {walk_id} FAILED at step {fb.get('last_performed')}: {fb.get('error_code')} {fb.get('message')}")
    elif fb.get("stopped"):
        code = EXIT_STOPPED
        cx.say(f"walk {walk_id} stopped after step {fb.get('last_performed')}")
    else:
        code = EXIT_OK
        took = out["timing"].get("elapsed_s")
        cx.say(f"walk {walk_id} FINISHED: {total} steps" + (f" in {took:.1f} s" if took is not None else "")
               + (f" (planned {out['planned_duration_s']:.1f} s)" if out["planned_duration_s"] > 0 else ""))
    if not cx.json:
        print(f"{out['state']}{' (stopped)' if out['stopped'] else ''}: walk {walk_id}, last step performed "
              f"{out['last_performed']} of {plan['steps'][-1]['index']}")
    return out, code
