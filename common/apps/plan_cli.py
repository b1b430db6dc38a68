"""``footstep plan``: ask the planner for a plan, show live progress, print the plan as a table.

The request building and the progress line are shared with ``footstep walk``.
"""
from __future__ import annotations

import math
import sys
import time
import uuid
from typing import Annotated, Any

import typer

from common.apps.client_cli import CommandFailed, Context, client_command

Triple = tuple[float, float, float]

GoalOpt = Annotated[Triple | None, typer.Option(
    "--goal", metavar="X Y YAW", help="goal stance centre and heading (m, m, rad; degrees with --yaw-deg)")]
StartOpt = Annotated[Triple | None, typer.Option(
    "--start", metavar="X Y YAW", help="start stance centre (default: the robot's current feet)")]
YawDegOpt = Annotated[bool, typer.Option("--yaw-deg", help="read the YAW of --goal and --start in degrees")]
SeparationOpt = Annotated[float | None, typer.Option(
    "--separation", metavar="M", min=0.05, max=1.0,
    help="foot separation of the --goal and --start stances (default: the robot's, 0.22 m for --start)")]
ParamsOpt = Annotated[str, typer.Option("--params", metavar="SET", help="parameter set (default: the active one)")]
TimeOpt = Annotated[float, typer.Option("--time", metavar="S", min=0.01, help="planning time budget in s")]
FirstOpt = Annotated[bool, typer.Option("--first", help="stop at the first solution")]
PlanModeOpt = Annotated[str, typer.Option("--plan-mode", metavar="3d|2d",
                                          help="3d: full terrain; 2d: flat floor plus occupancy")]

DEFAULT_SEPARATION = 0.22


def heading(value: float, degrees: bool, what: str, say: Any = None) -> float:
    """A yaw in radians; warns when a radian value looks like degrees (|yaw| > 2 pi)."""
    if degrees:
        return math.radians(value)
    if abs(value) > 2 * math.pi:
        (say or _warn)(f"warning: {what} yaw {value:g} rad is more than a full turn; "
                       f"did you mean {value:g} degrees (--yaw-deg)?")
    return value


def _warn(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def build_request(goal: Triple, start: Triple | None = None, *, yaw_deg: bool = False,
                  separation: float | None = None, params: str = "", time_budget: float = 2.0,
                  first: bool = False, plan_mode: str = "3d", say: Any = None) -> Any:
    """The StepPlanRequest of the command-line flags.

    ``separation`` makes the goal a pair of feet that far apart (with or without ``start``); without it the goal
    is a pose and the planner places the feet with the robot's own separation.
    """
    from common.model.messages import Feet, Pose, StepPlanRequest
    if plan_mode not in ("3d", "2d"):
        raise ValueError(f"--plan-mode must be 3d or 2d, not {plan_mode!r}")
    gx, gy, gyaw = goal
    goal_pose = Pose.from_xyz_rpy(gx, gy, 0.0, yaw=heading(gyaw, yaw_deg, "goal", say))
    req = StepPlanRequest(id=uuid.uuid4().hex[:12], parameter_set=params, mode=plan_mode,
                          max_planning_time=time_budget, first_solution_only=first,
                          goal=Feet.from_pose(goal_pose, separation) if separation is not None else goal_pose)
    if start is not None:
        sx, sy, syaw = start
        req.start = Feet.from_pose(Pose.from_xyz_rpy(sx, sy, 0.0, yaw=heading(syaw, yaw_deg, "start", say)),
                                   separation if separation is not None else DEFAULT_SEPARATION)
    return req


def fmt_num(value: Any, digits: int = 3) -> str:
    """A number for people: rounded, ``-`` when missing."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


class Progress:
    """The live planning line on stderr (rewritten in place on a terminal, one line per update otherwise)."""

    def __init__(self, request_id: str, quiet: bool = False):
        self.rid = request_id
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.shown = False

    def __call__(self, fb: dict[str, Any]) -> None:
        if self.quiet or "expansions" not in fb:
            return
        line = (f"planning {self.rid}: {fb.get('expansions', 0):>7} expansions  eps {fmt_num(fb.get('epsilon'), 2)}"
                f"  best cost {fmt_num(fb.get('best_cost'))}  {time.monotonic() - self.t0:5.2f} s")
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr, flush=True)
        self.shown = True

    def close(self) -> None:
        if self.shown and self.tty:
            print(file=sys.stderr)


def request_plan(cx: Context, req: Any) -> dict[str, Any]:
    """Plan with live progress; the StepPlanResult (CommandFailed when the planner found no plan)."""
    progress = Progress(req.id, quiet=cx.json)
    cx.extra["plan_request"] = req.id
    try:
        result = cx.client.plan(req, on_feedback=progress)
    finally:
        progress.close()
    if not result.get("ok", True) or not result.get("plan", {}).get("steps"):
        err = result.get("error") or {}
        raise CommandFailed(err.get("code", "NO_SOLUTION"), err.get("message", "the planner found no plan"))
    return result


def format_plan(plan: dict[str, Any]) -> str:
    """The plan's steps as a fixed-width table: pose, swing apex, timing (start, swing, transfer), swing path
    points (0: the controller's own profile), cost, risk, support."""
    from common.model.messages import Pose
    rows = ["  idx  leg        x       y       z     yaw   swing  start  swing_s  trans_s  path   cost   risk  "
            "support  valid"]
    for s in plan.get("steps", []):
        pose = Pose.from_dict(s["foot"]["pose"])
        swing_s = s.get("swing_duration", s.get("step_duration", 0))
        rows.append(f"  {s['index']:>3}  {s['foot']['leg']:<5} {pose.x:7.3f} {pose.y:7.3f} {pose.z:7.3f} {pose.yaw:7.3f}"
                    f"  {s.get('swing_height', 0):6.3f} {s.get('start_time', 0):6.2f}  {swing_s:7.2f}"
                    f"  {s.get('transfer_duration', 0):7.2f}  {len(s.get('swing_path', [])):>4}"
                    f" {s.get('cost', 0):6.3f} {s.get('risk', 0):6.3f}"
                    f"  {s.get('support', 1):7.2f}  {'yes' if s.get('valid', True) else 'NO'}")
    return "\n".join(rows)


def summary(result: dict[str, Any]) -> str:
    """One line about a plan: steps, cost, walking time, epsilon, planning time, parameter set and terrain version."""
    plan, stats = result["plan"], result.get("stats", {})
    walk = f", walk {fmt_num(plan.get('total_duration'), 2)} s" if plan.get("total_duration") else ""
    return (f"{len(plan['steps'])} steps, cost {fmt_num(plan.get('cost'))}{walk}, "
            f"epsilon {fmt_num(plan.get('final_epsilon'), 2)}, "
            f"planning {fmt_num(stats.get('planning_time'))} s, {stats.get('expansions', '?')} expansions, "
            f"parameter set {plan.get('parameter_set')} r{plan.get('parameter_revision')}, "
            f"terrain version {plan.get('terrain_version')}")


def _cancel_on_interrupt(cx: Context) -> bool:
    """Ctrl-C while planning: cancel the request at the planner, then leave."""
    rid = cx.extra.get("plan_request")
    if rid:
        try:
            cx.client.request("planner/cancel", {"id": rid}, timeout=1.0)
        except Exception:
            pass
    return False


def _check(goal: Triple | None = None, plan_mode: str = "3d", **_: Any) -> None:
    if goal is None:
        raise CommandFailed("INVALID_REQUEST", "--goal X Y YAW is required", exit_code=2)
    if plan_mode not in ("3d", "2d"):
        raise CommandFailed("INVALID_REQUEST", f"--plan-mode must be 3d or 2d, not {plan_mode!r}", exit_code=2)


@client_command("plan", on_interrupt=_cancel_on_interrupt, check=_check)
def plan(cx: Context, goal: GoalOpt = None, start: StartOpt = None, yaw_deg: YawDegOpt = False,
         separation: SeparationOpt = None, params: ParamsOpt = "", time_budget: TimeOpt = 2.0,
         first: FirstOpt = False, plan_mode: PlanModeOpt = "3d") -> dict[str, Any]:
    """Plan footsteps to a goal pose and print the plan (live progress on stderr)."""
    req = build_request(goal, start, yaw_deg=yaw_deg, separation=separation, params=params, time_budget=time_budget,
                        first=first, plan_mode=plan_mode)
    result = request_plan(cx, req)
    if not cx.json:
        print(format_plan(result["plan"]))
        print("\n" + summary(result))
    return result


def main(argv: list[str] | None = None) -> int:
    """``python -m common.apps.plan_cli ...``: the same as ``footstep plan ...``."""
    from common.apps.cli import main as cli_main
    return cli_main(["plan", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
