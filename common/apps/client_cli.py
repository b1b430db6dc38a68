"""What every client verb of ``footstep`` shares: the session flags, ``--json``, errors and Ctrl-C.

A verb is a plain function ``verb(cx: Context, **its_options) -> result``; ``client_command`` adds the shared
flags to its signature (so typer lists them in its help), opens the session with a connect timeout, runs the
verb in a worker thread, and prints the result (``--json``: one JSON object on stdout, errors too). Zenoh calls
block where a signal cannot reach them, so the main thread only waits: Ctrl-C ends the command at once with
exit 130, or asks the verb's ``on_interrupt`` what to do.
"""
from __future__ import annotations

import functools
import inspect
import json
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any

import typer

from common.runtime.interrupts import allow_interrupt

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class CommandFailed(Exception):
    """A verb's own failure: shown as ``footstep VERB: message`` (or a JSON error) with an exit code."""

    def __init__(self, code: str, message: str, exit_code: int = EXIT_FAILED, details: dict[str, Any] | None = None):
        super().__init__(message)
        self.code = code
        self.message = message
        self.exit_code = exit_code
        self.details = details or {}


@dataclass
class Context:
    """The open session and output settings a verb works with."""

    session: Any
    client: Any
    namespace: str
    json: bool
    stop: threading.Event = field(default_factory=threading.Event)
    extra: dict[str, Any] = field(default_factory=dict)

    def say(self, text: str) -> None:
        """A line for people (stderr, nothing in ``--json`` mode)."""
        if not self.json:
            print(text, file=sys.stderr, flush=True)


def round_floats(obj: Any, digits: int = 4) -> Any:
    """``obj`` with every float rounded, for output people read."""
    if isinstance(obj, float):
        return round(obj, digits)
    if isinstance(obj, dict):
        return {k: round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [round_floats(v, digits) for v in obj]
    return obj


def print_json(obj: Any) -> None:
    """One JSON document on stdout (numpy values and arrays through the project codec)."""
    from common.model import codec
    print(codec.encode(obj, codec.JSON).decode(), flush=True)


def error_object(code: str, message: str, path: str | None = None, **details: Any) -> dict[str, Any]:
    """The error shape of every service reply (schemas/error.json), for the CLI's own errors too."""
    err: dict[str, Any] = {"code": code, "message": message}
    if path:
        err["path"] = path
    err.update(details)
    return {"error": err}


def report_error(verb: str, as_json: bool, code: str, message: str, path: str | None = None, **details: Any) -> None:
    """Print a failure: a JSON error on stdout with ``--json``, else ``footstep VERB: message`` on stderr."""
    if as_json:
        print_json(error_object(code, message, path, **details))
    else:
        print(f"footstep {verb}: {message}" + (f" ({code})" if code not in ("FAILED",) else ""), file=sys.stderr,
              flush=True)


def wait_interruptibly(work: Callable[[], Any], on_interrupt: Callable[[], bool] | None = None) -> Any:
    """Run ``work`` on a daemon thread and wait for it where Ctrl-C can reach us.

    ``on_interrupt`` (if any) is asked after a Ctrl-C whether to keep waiting (True) or give up (False, raising
    KeyboardInterrupt); a second Ctrl-C while it asks gives up too.
    """
    allow_interrupt()
    box: dict[str, Any] = {}
    done = threading.Event()

    def run() -> None:
        try:
            box["value"] = work()
        except BaseException as e:  # handed to the waiting thread
            box["error"] = e
        finally:
            done.set()

    threading.Thread(target=run, name="footstep-cli", daemon=True).start()
    while True:
        try:
            while not done.wait(0.1):
                pass
            break
        except KeyboardInterrupt:
            if on_interrupt is None or not on_interrupt():
                raise
    if "error" in box:
        raise box["error"]
    return box.get("value")


def hard_exit(code: int) -> None:
    """Leave now: a worker may sit in a Zenoh call that interpreter shutdown would wait for."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


#: Set by the console entry point (``cli.run``): a client command then ends its process with ``os._exit`` once
#: its output is flushed. Interpreter shutdown with Zenoh's threads still running aborts now and then (SIGABRT,
#: "FATAL: exception not rethrown"), which turned a clean exit 1 into -6 in CI. In-process callers keep returns.
EXIT_HARD = False


def finish(code: int) -> int:
    """A client command's exit code: returned, or (from the console entry point) the process ends with it."""
    if EXIT_HARD:
        hard_exit(code)
    return code


# ---------------------------------------------------------------------------------------------- shared flags

ConnectOpt = Annotated[list[str] | None, typer.Option(
    "--connect", metavar="ENDPOINT", help="router endpoint, repeatable (default: tcp/127.0.0.1:7447)",
    rich_help_panel="Session")]
NamespaceOpt = Annotated[str, typer.Option(
    "--namespace", metavar="NS", envvar="FOOTSTEP_NAMESPACE", help="key-space prefix, e.g. atlas/footstep",
    rich_help_panel="Session")]
ZenohConfigOpt = Annotated[str | None, typer.Option(
    "--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file (default: $ZENOH_CONFIG)",
    rich_help_panel="Session")]
ModeOpt = Annotated[str, typer.Option("--mode", help="Zenoh session mode: client or peer", rich_help_panel="Session")]
TimeoutOpt = Annotated[float, typer.Option(
    "--timeout", metavar="S", min=0.1, help="give up when no router answers within S seconds",
    rich_help_panel="Session")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print the result (or the error) as one JSON object")]

_SHARED = (
    ("connect", ConnectOpt, None),
    ("namespace", NamespaceOpt, "footstep"),
    ("zenoh_config", ZenohConfigOpt, None),
    ("mode", ModeOpt, "client"),
    ("timeout", TimeoutOpt, 5.0),
    ("json_out", JsonOpt, False),
)


def client_command(name: str, on_interrupt: Callable[[Context], bool] | None = None,
                   check: Callable[..., None] | None = None) -> Callable:
    """Make ``fn(cx, **options)`` a typer command with the shared flags, run as described in the module doc.

    ``check(**options)`` runs before any session opens and may raise CommandFailed (a usage mistake).
    """

    def decorate(fn: Callable[..., Any]) -> Callable[..., None]:
        sig = inspect.signature(fn)
        hints = typing_hints(fn)
        own = [p.replace(annotation=hints.get(p.name, p.annotation), kind=inspect.Parameter.KEYWORD_ONLY)
               for p in sig.parameters.values() if p.name != "cx"]
        shared = [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a) for n, a, d in _SHARED]

        @functools.wraps(fn)
        def command(**kwargs: Any) -> None:
            common = {n: kwargs.pop(n) for n, _, _ in _SHARED}
            if check is not None:
                try:
                    check(**kwargs)
                except CommandFailed as e:
                    report_error(name, bool(common["json_out"]), e.code, e.message, **e.details)
                    raise typer.Exit(e.exit_code) from None
            raise typer.Exit(run_verb(name, fn, common, kwargs, on_interrupt))

        command.__signature__ = sig.replace(parameters=own + shared, return_annotation=None)
        command.__annotations__ = {**{p.name: p.annotation for p in own}, **{n: a for n, a, _ in _SHARED}}
        return command

    return decorate


def typing_hints(fn: Callable[..., Any]) -> dict[str, Any]:
    """The evaluated annotations of ``fn`` (with extras such as typer's ``Annotated`` metadata kept)."""
    import typing
    return typing.get_type_hints(fn, include_extras=True)


def run_verb(name: str, fn: Callable[..., Any], common: dict[str, Any], kwargs: dict[str, Any],
             on_interrupt: Callable[[Context], bool] | None = None) -> int:
    """Open the session, run the verb interruptibly, print its result; the exit code."""
    from common.runtime.client import FootstepClient
    from common.runtime.zenoh_session import SessionOptions, open_session

    as_json = bool(common["json_out"])
    opts = SessionOptions(mode=common["mode"], connect=list(common["connect"] or []),
                          namespace=common["namespace"].strip("/"), zenoh_config=common["zenoh_config"],
                          connect_timeout=float(common["timeout"]))
    holder: dict[str, Any] = {}

    def work() -> Any:
        session = holder["session"] = open_session(opts)
        cx = Context(session, FootstepClient(session, opts.namespace), opts.namespace, as_json)
        holder["cx"] = cx
        return fn(cx, **kwargs)

    def interrupted() -> bool:
        cx = holder.get("cx")
        return bool(on_interrupt and cx is not None and on_interrupt(cx))

    try:
        result = wait_interruptibly(work, interrupted)
    except KeyboardInterrupt:
        report_error(name, as_json, "CANCELLED", "interrupted")
        hard_exit(EXIT_INTERRUPTED)  # not closing: a worker may still sit in a Zenoh call
        return EXIT_INTERRUPTED  # not reached
    except Exception as e:
        _close(holder.get("session"))
        return finish(_failure(name, as_json, e))
    # closed here, not in the worker: an interrupt handler may have been using the session until now
    _close(holder.get("session"))
    exit_code = EXIT_OK
    if isinstance(result, tuple):
        result, exit_code = result
    if as_json and result is not None:
        print_json(result)
    return finish(exit_code)


def _close(session: Any) -> None:
    if session is None:
        return
    try:
        session.close()
    except Exception:
        pass


def _failure(name: str, as_json: bool, e: Exception) -> int:
    """Report a verb's failure; its exit code (unknown exceptions are bugs and propagate)."""
    from common.model.errors import ServiceError
    from common.runtime.zenoh_session import RouterUnreachable
    if isinstance(e, RouterUnreachable):
        report_error(name, as_json, "TIMEOUT", str(e), endpoints=e.endpoints)
        return EXIT_FAILED
    if isinstance(e, ServiceError):
        report_error(name, as_json, e.code.value, e.message, e.path)
        return EXIT_FAILED
    if isinstance(e, CommandFailed):
        report_error(name, as_json, e.code, e.message, **e.details)
        return e.exit_code
    if isinstance(e, (ValueError, OSError)):
        report_error(name, as_json, "INVALID_REQUEST", str(e))
        return EXIT_USAGE
    raise e


def dumps(obj: Any) -> str:
    """Compact JSON for one line of output."""
    return json.dumps(round_floats(obj), separators=(",", ":"))
