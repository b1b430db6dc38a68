"""``python -m services.planner`` / ``footstep service planner``."""
from __future__ import annotations

import argparse
import logging
import sys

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
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s planner %(levelname)s %(message)s")
    from services.planner.service import PlannerService
    PlannerService(args).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
