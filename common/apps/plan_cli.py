"""``footstep plan``: ask the planner for a plan, show live progress, print the plan as a table."""
from __future__ import annotations

import argparse
import sys
import time
import uuid

from common.model import codec
from common.runtime.client import FootstepClient
from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.zenoh_session import add_session_args, open_session


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep plan", description="Plan footsteps to a goal pose and print the plan.")
    add_session_args(p)
    p.add_argument("--goal", nargs=3, type=float, required=True, metavar=("X", "Y", "YAW"),
                   help="goal stance centre and heading (m, m, rad)")
    p.add_argument("--start", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                   help="start stance centre (default: the robot's current feet)")
    p.add_argument("--params", default="", help="parameter set to plan with (default: the active one)")
    p.add_argument("--time", type=float, default=2.0, help="planning time budget in s (default: %(default)s)")
    p.add_argument("--first", action="store_true", help="stop at the first solution")
    p.add_argument("--plan-mode", dest="plan_mode", choices=("3d", "2d"), default="3d",
                   help="3d: full terrain; 2d: flat floor plus occupancy (default: 3d)")
    p.add_argument("--separation", type=float, default=0.22, help="foot separation for --start/--goal poses")
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of a table")
    return p


def format_plan(plan: dict) -> str:
    """The plan's steps as a fixed-width table."""
    rows = ["  idx  leg        x       y       z     yaw   swing   cost   risk  support  valid"]
    for s in plan.get("steps", []):
        pose = Pose.from_dict(s["foot"]["pose"])
        rows.append(f"  {s['index']:>3}  {s['foot']['leg']:<5} {pose.x:7.3f} {pose.y:7.3f} {pose.z:7.3f} {pose.yaw:7.3f}"
                    f"  {s.get('swing_height', 0):6.3f} {s.get('cost', 0):6.3f} {s.get('risk', 0):6.3f}"
                    f"  {s.get('support', 1):7.2f}  {'yes' if s.get('valid', True) else 'NO'}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    gx, gy, gyaw = args.goal
    req = StepPlanRequest(id=uuid.uuid4().hex[:12], goal=Pose.from_xyz_rpy(gx, gy, 0.0, yaw=gyaw),
                          parameter_set=args.params, mode=args.plan_mode, max_planning_time=args.time,
                          first_solution_only=args.first)
    if args.start:
        sx, sy, syaw = args.start
        req.start = Feet.from_pose(Pose.from_xyz_rpy(sx, sy, 0.0, yaw=syaw), args.separation)
    session = open_session(args)
    client = FootstepClient(session, args.namespace)
    t0 = time.monotonic()
    tty = sys.stderr.isatty()

    def progress(fb: dict) -> None:
        if "expansions" in fb:
            line = (f"planning {req.id}: {fb.get('expansions', 0):>7} expansions  eps {fb.get('epsilon', float('nan')):4.2f}"
                    f"  best cost {fb.get('best_cost') if fb.get('best_cost') is not None else '-'}"
                    f"  {time.monotonic() - t0:5.2f} s")
            print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)

    try:
        result = client.plan(req, on_feedback=progress)
    except ServiceError as e:
        print(f"\nfootstep plan: {e}", file=sys.stderr)
        return 1
    finally:
        session.close()
    if tty:
        print(file=sys.stderr)
    if args.json:
        print(codec.encode(result, codec.JSON).decode())
        return 0
    plan, stats = result["plan"], result.get("stats", {})
    print(format_plan(plan))
    print(f"\n{len(plan['steps'])} steps, cost {plan['cost']:.3f}, epsilon {plan.get('final_epsilon')}, "
          f"planning {stats.get('planning_time', float('nan')):.3f} s, {stats.get('expansions', '?')} expansions, "
          f"parameter set {plan.get('parameter_set')} r{plan.get('parameter_revision')}, "
          f"terrain version {plan.get('terrain_version')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
