"""The ``footstep`` command: one entry point for the operator's verbs, the services and the tools.

Two tables say what it runs. ``VERBS`` are typer commands (``module:function``, made with
``client_cli.client_command``); ``COMMANDS`` are modules with a ``main(argv)`` that parse their own flags
(services, router, launcher, demo, ...), imported only when run. Adding a command is one line in one table.
"""
from __future__ import annotations

import importlib
import sys
from typing import Annotated

import typer

try:  # typer >= 0.22 carries its own copy of click
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - older typer on the real click
    from click import exceptions as click_errors

# name: (module with main(argv), one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "router": ("common.runtime.router", "run a loopback Zenoh router"),
    "service": ("", "run one service: footstep service terrain|planner|step_control|params|ros2"),
    "up": ("common.apps.launcher", "start a router and the four services, restart any that dies"),
    "demo": ("common.apps.demo", "the whole pipeline on a simulated DRC course, with a Rerun recording"),
    "params": ("common.apps.params_cli", "list, show, set and activate parameter sets"),
    "sim-sensor": ("services.terrain.sim_sensor", "publish simulated lidar scans of a scenario"),
    "secure": ("common.apps.secure_cli", "make certificates and Zenoh configs for a secured deployment"),
}
# name: "module:function" of a typer command
VERBS: dict[str, str] = {
    "walk": "common.apps.walk_cli:walk",
    "plan": "common.apps.plan_cli:plan",
    "pause": "common.apps.control_cli:pause",
    "resume": "common.apps.control_cli:resume",
    "stop": "common.apps.control_cli:stop",
    "cancel": "common.apps.control_cli:cancel",
    "status": "common.apps.status_cli:status",
}
#: COMMANDS that are clients of running services: they get the client connect timeout and Ctrl-C handling
CLIENT_COMMANDS = {"params"}
SERVICES = ("terrain", "planner", "step_control", "params", "ros2")
PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}

app = typer.Typer(name="footstep", no_args_is_help=True, add_completion=False, suggest_commands=True,
                  help="3D footstep planning for humanoid robots, as Zenoh services.",
                  epilog="footstep COMMAND --help shows a command's options. Session options every client command "
                         "takes: --connect EP --namespace NS --zenoh-config FILE --timeout S --json.")


def _version(value: bool) -> None:
    if value:
        from common.version import version
        print(f"footstep {version()}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool | None, typer.Option("--version", callback=_version, is_eager=True,
                                                          help="print the installed version and exit")] = None
          ) -> None:
    """3D footstep planning for humanoid robots, as Zenoh services."""


def run_module(module: str, argv: list[str]) -> int:
    """Import ``module`` and call its ``main(argv)``."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        print(f"footstep: this command is not available in this installation ({e})", file=sys.stderr)
        return 2
    return int(mod.main(argv) or 0)


def run_client_module(module: str, argv: list[str]) -> int:
    """A client COMMAND: bounded connect, and Ctrl-C ends it at once (exit 130) even inside a Zenoh call."""
    from common.apps.client_cli import EXIT_INTERRUPTED, finish, hard_exit, wait_interruptibly
    from common.runtime.zenoh_session import CLIENT_CONNECT_TIMEOUT, RouterUnreachable, set_default_connect_timeout
    set_default_connect_timeout(CLIENT_CONNECT_TIMEOUT)
    try:
        return finish(int(wait_interruptibly(lambda: run_module(module, argv)) or 0))
    except KeyboardInterrupt:
        print("footstep: interrupted", file=sys.stderr)
        hard_exit(EXIT_INTERRUPTED)
    except RouterUnreachable as e:
        print(f"footstep: {e}", file=sys.stderr)
    return finish(1)


def _service(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: footstep service {{{','.join(SERVICES)}}} [options]")
        return 0 if argv else 2
    if argv[0] not in SERVICES:
        print(f"footstep: unknown service {argv[0]!r}; choose one of {', '.join(SERVICES)}", file=sys.stderr)
        return 2
    return run_module(f"services.{argv[0]}.__main__", argv[1:])


def _register_module(name: str, module: str, help_text: str) -> None:
    def command(ctx: typer.Context) -> None:
        args = list(ctx.args)
        if name == "service":
            raise typer.Exit(_service(args))
        runner = run_client_module if name in CLIENT_COMMANDS else run_module
        raise typer.Exit(runner(module, args))

    app.command(name, help=help_text, context_settings=PASS_THROUGH, add_help_option=False)(command)


def _register_verb(name: str, target: str) -> None:
    module, _, attr = target.partition(":")
    fn = getattr(importlib.import_module(module), attr)
    app.command(name)(fn)


for _name, _target in VERBS.items():
    _register_verb(_name, _target)
for _name, (_module, _help) in COMMANDS.items():
    _register_module(_name, _module, _help)


class VerbParser:
    """``parse_args(argv)`` for a verb: checks its flags without running it (for tools and the docs tests)."""

    def __init__(self, name: str):
        self.name = name
        self.command = typer.main.get_command(app).commands[name]

    def parse_args(self, argv: list[str]) -> dict:
        try:
            return self.command.make_context(f"footstep {self.name}", list(argv)).params
        except click_errors.ClickException as e:
            raise SystemExit(f"footstep {self.name}: {e.format_message()}") from e


def main(argv: list[str] | None = None) -> int:
    """Run ``footstep ARGV``; the exit code. Usage errors are JSON too when ``--json`` is among the arguments."""
    args = list(sys.argv[1:] if argv is None else argv)
    command = typer.main.get_command(app)
    try:
        rc = command.main(args=args, prog_name="footstep", standalone_mode=False)
    except typer.Exit as e:
        return int(e.exit_code or 0)
    except click_errors.UsageError as e:
        if "--json" in args:
            from common.apps.client_cli import error_object, print_json
            print_json(error_object("INVALID_REQUEST", e.format_message()))
        else:
            e.show()
        return 2
    except typer.Abort:
        print("footstep: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


def run() -> None:
    """The ``footstep`` console entry point: ``main`` with client commands ending hard (``client_cli.EXIT_HARD``)."""
    from common.apps import client_cli
    client_cli.EXIT_HARD = True
    sys.exit(main())


if __name__ == "__main__":
    run()
