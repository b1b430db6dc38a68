"""``python -m services.terrain`` (and ``footstep service terrain``): run the terrain service."""
from __future__ import annotations

import argparse
import logging
import sys

from common.runtime.zenoh_session import add_session_args
from services.terrain.config import DEFAULT_CONFIG
from services.terrain.service import TerrainService
from services.terrain.sim_sensor import default_mode


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep service terrain",
                                description="Fuse point clouds into a versioned elevation map and serve it.")
    add_session_args(p)
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="terrain plugin sets and default parameters (YAML)")
    p.add_argument("--state-dir", default=None,
                   help="the service's own files: its durable map and the maps saved by name "
                        "(default: the --map-file's directory, else STATE/NAMESPACE/terrain, STATE being "
                        "$FOOTSTEP_STATE_DIR or ./var)")
    p.add_argument("--map-file", default=None,
                   help="the durable map (default: STATE_DIR/map.fmap): loaded at start, saved periodically and "
                        "on shutdown")
    p.add_argument("--resume-map", action="store_true",
                   help="continue the durable map however old it is (default: only within terrain/resume_window, "
                        "60 s, of its last save; a colder start begins empty and keeps it as maps/previous)")
    p.add_argument("--log-level", default="INFO")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    default_mode(args, argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    service = TerrainService(args, config=args.config, map_file=args.map_file, state_dir=args.state_dir,
                             resume_map=args.resume_map)
    print(f"terrain service up (namespace {service.svc.ns})", flush=True)
    service.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
