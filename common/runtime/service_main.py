"""The ``main`` of a service process that needs nothing before it runs: parse the command line, log with the
service's name, then import, build and run the service (the import waits until after the parse, so ``--help``
and a bad flag answer at once)."""
from __future__ import annotations

import argparse
import importlib
import logging


def serve(name: str, parser: argparse.ArgumentParser, service: str, argv: list[str] | None = None) -> int:
    """Run ``service`` (``module:Class``, built from the parsed arguments) until it stops; the exit status."""
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s")
    module, cls = service.split(":")
    getattr(importlib.import_module(module), cls)(args).run()
    return 0
