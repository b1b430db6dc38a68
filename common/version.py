"""The installed version of footstep, from the package metadata (one number for the CLI and every service)."""
from __future__ import annotations

import functools
from importlib import metadata

DISTRIBUTION = "footstep-planning"


@functools.lru_cache(maxsize=1)
def version() -> str:
    """``project.version`` of the installed distribution ("0+unknown" when run from an uninstalled tree)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "0+unknown"
