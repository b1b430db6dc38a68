"""numba's cache locator for the project's kernels: the content key's directory, laid out like the packages.

numba's own locators name a cache directory after the source file's absolute path and stamp an entry with the
file (its modification time in older numba); this one names it after the file's path inside the packages and
stamps it with the file's content, so a copy of the tree or an installed wheel with the same sources loads the
same compiled code. ``common/runtime/kernel_cache.py`` chooses the directory and installs it. numba asks a
locator only for the methods below, so it needs no numba base class, and this module imports numba only in
``install``: importing it never starts the import of numba that configures the cache.
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

log = logging.getLogger("footstep.kernels")


class ContentKeyedLocator:
    """Caches a function of a file in ``root``'s packages in ``directory/<the file's folder in the packages>``."""

    directory: Path | None = None
    root: Path = Path("/")
    packages: tuple[str, ...] = ()

    def __init__(self, py_func: Any, py_file: Path, rel: Path) -> None:
        self._py_file = str(py_file)  # numba's warnings name it
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(self.directory / rel.parent)
        self._stamp = _content(py_file)

    def ensure_cache_path(self) -> None:
        """Create the directory and check that it can be written (OSError if not), as numba's locators do."""
        os.makedirs(self._cache_path, exist_ok=True)
        tempfile.TemporaryFile(dir=self._cache_path).close()

    def get_cache_path(self) -> str:
        """The directory of this function's index and data files."""
        return self._cache_path

    def get_source_stamp(self) -> str:
        """The source file's SHA-256: an entry is valid for exactly the content it was compiled from."""
        return self._stamp

    def get_disambiguator(self) -> str:
        """The function's first line, as numba's own locators (two functions of one name in a file)."""
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> ContentKeyedLocator | None:
        """A locator for a function of the project's packages; None for any other (numba's own locators)."""
        if cls.directory is None:
            return None
        path = Path(py_file).resolve()
        try:
            rel = path.relative_to(cls.root)
        except ValueError:
            return None
        if not rel.parts or rel.parts[0] not in cls.packages or not path.is_file():
            return None
        self = cls(py_func, path, rel)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


def install(directory: Path, root: Path, packages: tuple[str, ...]) -> None:
    """Cache every function of ``root``'s ``packages`` compiled with ``cache=True`` from now on in ``directory``."""
    from numba.core import caching, config

    ContentKeyedLocator.directory, ContentKeyedLocator.root = directory, root.resolve()
    ContentKeyedLocator.packages = packages
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.62
    if ContentKeyedLocator not in impl._locator_classes:
        impl._locator_classes.insert(0, ContentKeyedLocator)
    if getattr(config, "CACHE_LOCATOR_CLASSES", ""):
        log.warning("kernels: NUMBA_CACHE_LOCATOR_CLASSES is set, so numba caches the kernels where it says, "
                    "not in %s: an edited callee may run stale compiled code", directory)


@functools.cache
def _content(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
