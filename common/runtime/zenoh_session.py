"""The one place Zenoh sessions are opened: explicit endpoints, loopback defaults, no scouting.

Zenoh's own defaults listen on every interface and scout by multicast; this project never does either
unless the user's own config file (``--zenoh-config`` or ``ZENOH_CONFIG``) asks for it.
"""
from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field
from typing import Any

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_NAMESPACE = "footstep"
MODES = ("peer", "client", "router")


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
    g.add_argument("--rerun", nargs="+", default=[os.environ.get("FOOTSTEP_RERUN", "off")], metavar="SINK",
                   help="Rerun sink: off | save FILE | connect URL | spawn (default: %(default)s)")
    return parser


def options_from_args(args: argparse.Namespace) -> SessionOptions:
    """SessionOptions from parsed flags (see ``add_session_args``)."""
    mode = getattr(args, "mode", None) or ("peer" if args.listen and not args.connect else "client")
    return SessionOptions(mode=mode, connect=list(args.connect or []),
                          listen=list(args.listen or []), namespace=args.namespace.strip("/"),
                          zenoh_config=args.zenoh_config, rerun=rerun_spec(args))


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
        if opts.mode == "client":
            c["connect"]["timeout_ms"] = -1
    if opts.lease_ms:
        c["transport"] = {"link": {"tx": {"lease": int(opts.lease_ms), "keep_alive": 4}}}
    return zenoh.Config.from_json5(json.dumps(c))


def open_session(opts: SessionOptions | argparse.Namespace) -> zenoh.Session:
    """Open a Zenoh session from options or parsed CLI flags."""
    if isinstance(opts, argparse.Namespace):
        opts = options_from_args(opts)
    return zenoh.open(build_config(opts))


def session_options(connect: list[str] | str | None = None, listen: list[str] | str | None = None,
                    mode: str = "client", namespace: str = DEFAULT_NAMESPACE) -> SessionOptions:
    """Convenience for tests and scripts."""
    as_list = (lambda v: [v] if isinstance(v, str) else list(v or []))
    return SessionOptions(mode=mode, connect=as_list(connect), listen=as_list(listen), namespace=namespace)
