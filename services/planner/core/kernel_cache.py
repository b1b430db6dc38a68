"""Keep numba's on-disk cache of compiled callers in step with the callees they compiled in.

numba keys a cached function on its own source file only. A kernel that calls kernels from other files
(``fused_kernel.improve`` calls the heuristic, placement and snapping kernels) keeps its compiled copy of
them after those files change: after a ``git pull`` that edits only ``kernels.py`` the compiled search would
still run the old heuristic. ``flush_if_changed`` drops such a cache when any file it was compiled from changed.
"""
from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import Any


def sources_digest(modules: Iterable[ModuleType]) -> str:
    """SHA-256 over the source files of ``modules`` (in the given order)."""
    h = hashlib.sha256()
    for m in modules:
        h.update(Path(m.__file__).read_bytes())
    return h.hexdigest()


def flush_if_changed(dispatcher: Any, modules: Iterable[ModuleType]) -> bool:
    """Drop ``dispatcher``'s cached compilations when the sources of ``modules`` differ from the ones it was
    cached with (a ``.deps`` file beside numba's index); True when it flushed. Without a cache: nothing."""
    cache = getattr(dispatcher, "_cache", None)
    path = getattr(cache, "_cache_path", None)
    if cache is None or path is None:
        return False
    digest = sources_digest(modules)
    stamp = Path(path) / f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}.deps"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    cache.flush()
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass
    return True
