"""``footstep walk [PLAN.json | --goal X Y YAW]``: plan if needed, execute, follow the walk to its end.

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
        key = (done, note)
        if key == self.last:
            return
        self.last = key
        if self.bar is not None:
            self.bar.update(self.task, completed=done, description=note)
        else:
            print(f"walk {fb.get('walk_id')}: {done}/{self.total} steps performed, {note}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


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
    fb = cx.extra.get("feedback") or {}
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


def _check(plan_file: str | None = None, goal: Any = None, plan_mode: str = "3d", **_: Any) -> None:
    if (plan_file is None) == (goal is None):
        raise CommandFailed("INVALID_REQUEST", "give either PLAN.json or --goal X Y YAW", exit_code=2)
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
         = None) -> tuple[dict[str, Any], int]:
    """Walk to a goal (planning first) or walk a saved plan, and follow it to FINISHED or stopped."""
    out: dict[str, Any] = {}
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
        cx.say(f"walk {walk_id}: {'stitched into the running walk' if reply.get('stitched') else 'started'}, "
               f"{total} steps {first_index}..{plan['steps'][-1]['index']}")
        fb = follow(cx, walk_id, total, first_index, walk_timeout)
    finally:
        cx.extra["follower"].close()
    out.update({k: fb.get(k) for k in ("walk_id", "plan_id", "state", "stopped", "last_performed", "error_code",
                                       "message")})
    out["steps"] = total
    if fb.get("state") == "FAILED":
        code = EXIT_FAILED
        cx.say(f"walk {walk_id} FAILED at step {fb.get('last_performed')}: {fb.get('error_code')} {fb.get('message')}")
    elif fb.get("stopped"):
        code = EXIT_STOPPED
        cx.say(f"walk {walk_id} stopped after step {fb.get('last_performed')}")
    else:
        code = EXIT_OK
        cx.say(f"walk {walk_id} FINISHED: {total} steps")
    if not cx.json:
        print(f"{out['state']}{' (stopped)' if out['stopped'] else ''}: walk {walk_id}, last step performed "
              f"{out['last_performed']} of {plan['steps'][-1]['index']}")
    return out, code
