"""The one place Zenoh sessions are opened: explicit endpoints, loopback defaults, no scouting.

Zenoh's own defaults listen on every interface and scout by multicast; this project never does either
unless the user's own config file (``--zenoh-config`` or ``ZENOH_CONFIG``) asks for it.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from common.runtime.interrupts import allow_interrupt

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_NAMESPACE = "footstep"
MODES = ("peer", "client", "router")
#: How long a client command waits for its router unless ``--timeout`` says otherwise.
CLIENT_CONNECT_TIMEOUT = 5.0
#: After this long without a router, a waiting client says what it waits for.
WAIT_NOTICE_AFTER = 1.0
_default_connect_timeout: float | None = None


class RouterUnreachable(ConnectionError):
    """No router answered at the client's endpoints within its connect timeout."""

    def __init__(self, endpoints: list[str], timeout: float):
        self.endpoints = endpoints
        self.timeout = timeout
        super().__init__(f"no router at {', '.join(endpoints)} after {timeout:g} s "
                         "(start one with `footstep up`, or point --connect at yours)")


def set_default_connect_timeout(seconds: float | None) -> None:
    """Make sessions of this process give up on their router after ``seconds`` (None: wait, as services do)."""
    global _default_connect_timeout
    _default_connect_timeout = seconds


@dataclass
class SessionOptions:
    """How to open a session; built from CLI flags or by hand in tests."""

    mode: str = "client"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    namespace: str = DEFAULT_NAMESPACE
    zenoh_config: str | None = None
    rerun: str = "off"
    lease_ms: int | None = None
    connect_timeout: float | None = None  # client mode: give up after this long; None waits for the router
    timestamping: bool = False  # stamp every sample (what Zenoh's AdvancedPublisher cache needs; the ROS 2 gateway)


def add_session_args(parser: argparse.ArgumentParser, mode: str | None = None) -> argparse.ArgumentParser:
    """Add the flags every command that opens a session shares."""
    g = parser.add_argument_group("zenoh and rerun")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to connect to, repeatable (default: {DEFAULT_ROUTER} unless --listen is given)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, repeatable (default: none for services, "
                        f"{DEFAULT_ROUTER} for the router)")
    g.add_argument("--namespace", default=os.environ.get("FOOTSTEP_NAMESPACE", DEFAULT_NAMESPACE), metavar="NS",
                   help="key-space prefix, e.g. atlas/footstep (default: %(default)s)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh JSON5 config file; its own scouting and endpoint settings win "
                        "(default: $ZENOH_CONFIG if set)")
    g.add_argument("--mode", choices=MODES, default=mode,
                   help="Zenoh session mode (default: client of a router; peer when only --listen is given)")
    g.add_argument("--timeout", dest="connect_timeout", type=float, default=None, metavar="S",
                   help=f"give up when no router answers within S seconds (default: {CLIENT_CONNECT_TIMEOUT:g} for "
                        "client commands; services wait)")
    from common.pluginlib.config import ConfigDirAction
    parser.add_argument("--config-dir", action=ConfigDirAction, default=[], metavar="DIR",
                        help="a configuration directory layered over the shipped one and $FOOTSTEP_CONFIG "
                             "(params/, plugin_sets/, terrain/default.yaml); repeatable, later ones win")
    g.add_argument("--rerun", nargs="+", default=[os.environ.get("FOOTSTEP_RERUN", "off")], metavar="SINK",
                   help="Rerun sink: off | save FILE | connect URL | spawn (default: %(default)s)")
    return parser


def options_from_args(args: argparse.Namespace) -> SessionOptions:
    """SessionOptions from parsed flags (see ``add_session_args``)."""
    mode = getattr(args, "mode", None) or ("peer" if args.listen and not args.connect else "client")
    return SessionOptions(mode=mode, connect=list(args.connect or []),
                          listen=list(args.listen or []), namespace=args.namespace.strip("/"),
                          zenoh_config=args.zenoh_config, rerun=rerun_spec(args),
                          connect_timeout=_connect_timeout(getattr(args, "connect_timeout", None)))


def _connect_timeout(flag: float | None) -> float | None:
    if flag is not None:
        if not flag > 0:
            raise ValueError("--timeout must be a positive number of seconds")
        return float(flag)
    return _default_connect_timeout


def rerun_spec(args: argparse.Namespace) -> str:
    """The ``--rerun`` value as one string ("save demo.rrd")."""
    r = getattr(args, "rerun", "off")
    return " ".join(r) if isinstance(r, (list, tuple)) else str(r)


def build_config(opts: SessionOptions) -> zenoh.Config:
    """The Zenoh config for ``opts``: the user's file if given (flags override endpoints), else loopback-only."""
    user_file = opts.zenoh_config or os.environ.get("ZENOH_CONFIG")
    if user_file:
        cfg = zenoh.Config.from_file(user_file)
        cfg.insert_json5("mode", json.dumps(opts.mode))
        if opts.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(opts.connect))
        if opts.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(opts.listen))
        if opts.timestamping:
            cfg.insert_json5("timestamping/enabled", "true")
        return cfg
    c: dict[str, Any] = {
        "mode": opts.mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
    }
    connect = list(opts.connect)
    listen = list(opts.listen)
    if opts.mode == "router":
        listen = listen or [DEFAULT_ROUTER]
    elif not connect and not listen:
        connect = [DEFAULT_ROUTER]
    c["listen"] = {"endpoints": listen}
    if connect:
        c["connect"] = {"endpoints": connect}
        # no "timeout_ms": -1 (zenoh would block where no signal reaches): open_session retries instead
    if opts.timestamping:
        c["timestamping"] = {"enabled": True}
    if opts.lease_ms:
        c["transport"] = {"link": {"tx": {"lease": int(opts.lease_ms), "keep_alive": 4}}}
    return zenoh.Config.from_json5(json.dumps(c))


def open_session(opts: SessionOptions | argparse.Namespace,
                 notice: Callable[[str], None] | None = None) -> zenoh.Session:
    """Open a Zenoh session from options or parsed CLI flags.

    A client retries until its router answers and says what it waits for after ``WAIT_NOTICE_AFTER`` s
    (through ``notice``, default stderr): a service for as long as it takes, a client command until its
    ``connect_timeout``, then RouterUnreachable. Ctrl-C reaches it between attempts.
    """
    allow_interrupt()
    if isinstance(opts, argparse.Namespace):
        opts = options_from_args(opts)
    if opts.mode != "client":
        return zenoh.open(build_config(opts))
    return _open_client(opts, opts.connect_timeout, notice or _stderr)


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _open_client(opts: SessionOptions, timeout: float | None, notice: Callable[[str], None]) -> zenoh.Session:
    # zenoh's own client open either fails at once or (timeout_ms -1) blocks where Ctrl-C cannot reach it:
    # retry short attempts instead, so the caller stays interruptible and the deadline (if any) is ours
    start = time.monotonic()
    deadline = start + timeout if timeout is not None else float("inf")
    said = False
    while True:
        try:
            return zenoh.open(build_config(opts))
        except zenoh.ZError:
            pass
        now = time.monotonic()
        endpoints = opts.connect or [DEFAULT_ROUTER]
        if now >= deadline:
            raise RouterUnreachable(endpoints, float(timeout or 0.0))
        if not said and now - start >= WAIT_NOTICE_AFTER:
            notice(f"waiting for the router at {', '.join(endpoints)}\u2026 (Ctrl-C to give up)")
            said = True
        time.sleep(min(0.1, deadline - now))


def session_options(connect: list[str] | str | None = None, listen: list[str] | str | None = None,
                    mode: str = "client", namespace: str = DEFAULT_NAMESPACE,
                    connect_timeout: float | None = None) -> SessionOptions:
    """Convenience for tests and scripts."""
    as_list = (lambda v: [v] if isinstance(v, str) else list(v or []))
    return SessionOptions(mode=mode, connect=as_list(connect), listen=as_list(listen), namespace=namespace,
                          connect_timeout=connect_timeout)
