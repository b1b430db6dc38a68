"""``python -m services.planner`` / ``footstep service planner``."""
from __future__ import annotations

import argparse
import sys

from common.runtime.service_main import serve
from common.runtime.zenoh_session import add_session_args


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep service planner",
                                description="Answer footstep plan requests on {ns}/planner/plan, with live feedback, "
                                            "cancel and operator edits.")
    add_session_args(p)
    p.add_argument("--params", default="default", help="parameter set to start with until the params service "
                                                       "says otherwise (default: %(default)s)")
    p.add_argument("--queue-size", type=int, default=4, help="requests that may wait behind the running one; "
                                                             "more get BUSY (default: %(default)s)")
    p.add_argument("--feedback-rate", type=float, default=10.0, help="feedback messages per second (default: 10)")
    return p


def main(argv: list[str] | None = None) -> int:
    return serve("planner", build_parser(), "services.planner.service:PlannerService", argv)


if __name__ == "__main__":
    sys.exit(main())
