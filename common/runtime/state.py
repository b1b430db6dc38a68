"""Where services keep files: state per namespace (``STATE/{namespace}/{service}``), caches shared by content.

A namespace is a robot, so everything a service keeps about its robot (the durable map, the maps saved by name,
the params store, the walk journal) lives under its namespace: two robots started from one directory share
nothing. ``STATE`` is ``$FOOTSTEP_STATE_DIR``, else ``./var``; a service's explicit ``--state-dir`` (its own
directory) wins over both. Caches that depend only on code and parameters (the planner's step tables) are not
state: they live in one content-keyed directory, ``$FOOTSTEP_CACHE_DIR``, else the platform's user cache dir,
shared by every namespace and found whatever the state directory is.

Files of the layout before namespaces (``STATE/{service}``) belong to no robot in particular: the default
namespace takes them over (moved, with a one-line message); any other namespace leaves them alone and says so,
so a robot never starts from another robot's world.
"""
from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

from common.model.errors import ErrorCode, ServiceError
from common.runtime.names import safe_name

log = logging.getLogger("footstep.state")

STATE_ENV = "FOOTSTEP_STATE_DIR"
CACHE_ENV = "FOOTSTEP_CACHE_DIR"
#: The namespace that inherits the files of the layout before namespaces (the one every command defaulted to).
LEGACY_NAMESPACE = "footstep"
#: What identifies a service's files in the old ``STATE/{service}`` layout (nothing else there is moved).
LEGACY_FILES: dict[str, tuple[str, ...]] = {
    "terrain": ("map.fmap", "map.npz", "maps"),
    "params": ("sets", "active.json"),
}


def state_root() -> Path:
    """``$FOOTSTEP_STATE_DIR``, else ``./var``."""
    return Path(os.environ.get(STATE_ENV) or "var")


def namespace_path(namespace: str) -> Path:
    """The relative directory of a namespace (``atlas/footstep`` -> ``atlas/footstep``). A chunk that could not be
    a plain directory name (``..``, a leading ``.``, a wildcard) ends the service at start with a one-line
    SystemExit: its state would land outside STATE."""
    ns = namespace.strip("/")
    if not ns:
        return Path("_root")
    parts = ns.split("/")
    for part in parts:
        try:
            safe_name(part)
            if any(ch in part for ch in "*$?#"):
                raise ServiceError(ErrorCode.INVALID_REQUEST, "is a wildcard")
        except ServiceError as e:
            raise SystemExit(f"footstep: namespace {namespace!r} cannot name a state directory "
                             f"(chunk {part!r}: {e.message})") from None
    return Path(*parts)


def service_dir(service: str, namespace: str, explicit: str | os.PathLike | None = None) -> Path:
    """The directory ``service`` keeps ``namespace``'s files in: ``explicit`` if given, else
    ``STATE/{namespace}/{service}``, after taking over (or refusing) files of the layout before namespaces."""
    if explicit:
        return Path(explicit)
    root = state_root()
    target = root / namespace_path(namespace) / service
    adopt_legacy(root / service, target, LEGACY_FILES.get(service, ()), namespace, service)
    return target


def adopt_legacy(old: Path, new: Path, names: Iterable[str], namespace: str, what: str) -> list[Path]:
    """Move the files ``names`` of ``old`` into ``new`` when ``namespace`` is the default one and ``new`` has none
    of them yet; otherwise leave them and say in one line why they are not read. Returns what was moved."""
    found = [old / n for n in names if (old / n).exists()]
    if not found or old.resolve() == new.resolve():
        return []
    shown = ", ".join(p.name for p in found)
    if namespace.strip("/") != LEGACY_NAMESPACE:
        log.warning("%s: not reading %s in %s (state from before per-namespace state; it may be another robot's); "
                    "move it to %s if it is namespace %s's", what, shown, old, new, namespace)
        return []
    if any((new / p.name).exists() for p in found):
        log.warning("%s: not reading %s in %s (state from before per-namespace state): %s already has its own",
                    what, shown, old, new)
        return []
    new.mkdir(parents=True, exist_ok=True)
    for p in found:
        shutil.move(str(p), str(new / p.name))
    log.warning("%s: moved %s from %s to %s (state is kept per namespace now)", what, shown, old, new)
    return [new / p.name for p in found]


def cache_root() -> Path:
    """``$FOOTSTEP_CACHE_DIR``, else the platform's user cache directory for footstep (``~/.cache/footstep``)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    import platformdirs
    return Path(platformdirs.user_cache_dir("footstep", appauthor=False))


def cache_dir(kind: str) -> Path:
    """The shared, content-keyed cache of one kind (``step_tables``); its entries are named by their key."""
    return cache_root() / kind
