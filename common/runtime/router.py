"""A Zenoh router in router mode (no zenohd needed): ``footstep router --listen tcp/127.0.0.1:7447``.

With ``--connect tcp/OTHER:PORT`` it joins another router: the two form a mesh and Zenoh routes between them (a
robot-side router with the services, an operator-side one with the operator's clients; see docs/deploy.md).
"""
from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading
import time

from common.runtime.zenoh_session import add_session_args, build_config, open_session, options_from_args


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 10.0, host: str = "127.0.0.1") -> None:
    """Return once something listens on ``host:port`` (a router that has bound its port); TimeoutError after
    ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on {host}:{port} after {timeout} s")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep router",
                                description="Run a loopback Zenoh router that services and clients connect to; "
                                            "--connect ENDPOINT joins another router (a mesh).")
    add_session_args(p, mode="router")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.mode = "router"
    session = open_session(args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    endpoints = args.listen or (json.loads(build_config(options_from_args(args)).get_json("listen/endpoints"))
                                if args.zenoh_config else ["tcp/127.0.0.1:7447"])
    joined = f"; joined {', '.join(args.connect)}" if args.connect else ""
    print(f"footstep router {session.zid()} listening on {', '.join(endpoints)}{joined}", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
