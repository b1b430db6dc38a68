"""``python -m services.params`` / ``footstep service params``."""
from __future__ import annotations

import argparse
import sys

from common.runtime.service_main import serve
from common.runtime.zenoh_session import add_session_args


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep service params",
                                description="Serve named parameter sets and publish the active set of each role.")
    add_session_args(p)
    p.add_argument("--state-dir", default=None, help="where updates and active sets are kept "
                                                     "(default: STATE/NAMESPACE/params, STATE being "
                                                     "$FOOTSTEP_STATE_DIR or ./var)")
    return p


def main(argv: list[str] | None = None) -> int:
    return serve("params", build_parser(), "services.params.service:ParamsService", argv)


if __name__ == "__main__":
    sys.exit(main())
