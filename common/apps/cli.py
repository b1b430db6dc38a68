"""The ``footstep`` command: one entry point that dispatches to the services and tools by name.

Commands are imported lazily by module path, so ``common`` never imports a service and ``footstep --help``
stays fast.
"""
from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "router": ("common.runtime.router", "run a loopback Zenoh router"),
    "service": ("", "run one service: footstep service terrain|planner|step_control|params"),
    "up": ("common.apps.launcher", "start a router and the four services, restart any that dies"),
    "demo": ("common.apps.demo", "the whole pipeline on a simulated DRC course, with a Rerun recording"),
    "plan": ("common.apps.plan_cli", "ask the planner for a plan and print it (live progress)"),
    "params": ("common.apps.params_cli", "list, show, set and activate parameter sets"),
    "sim-sensor": ("services.terrain.sim_sensor", "publish simulated lidar scans of a scenario"),
    "secure": ("common.apps.secure_cli", "make certificates and Zenoh configs for a secured deployment"),
}
SERVICES = ("terrain", "planner", "step_control", "params")


def usage() -> str:
    lines = ["usage: footstep COMMAND [options]   (footstep COMMAND --help for its options)", "",
             "3D footstep planning for humanoid robots, as Zenoh services.", "", "commands:"]
    lines += [f"  {name:<11} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "common options: --connect EP --listen EP --namespace NS --zenoh-config FILE "
              "--rerun off|save FILE|connect URL|spawn"]
    return "\n".join(lines)


def run_module(module: str, argv: list[str]) -> int:
    """Import ``module`` and call its ``main(argv)``."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        print(f"footstep: this command is not available in this installation ({e})", file=sys.stderr)
        return 2
    return int(mod.main(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd == "service":
        if not rest or rest[0] in ("-h", "--help"):
            print(f"usage: footstep service {{{','.join(SERVICES)}}} [options]")
            return 0 if rest else 2
        if rest[0] not in SERVICES:
            print(f"footstep: unknown service {rest[0]!r}; choose one of {', '.join(SERVICES)}", file=sys.stderr)
            return 2
        return run_module(f"services.{rest[0]}.__main__", rest[1:])
    if cmd not in COMMANDS:
        print(f"footstep: unknown command {cmd!r}\n\n{usage()}", file=sys.stderr)
        return 2
    return run_module(COMMANDS[cmd][0], rest)


if __name__ == "__main__":
    sys.exit(main())
