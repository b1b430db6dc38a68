"""Where numba caches the project's compiled kernels: one directory per content of their sources, so no compiled
code outlives an edit.

numba keys a function cached with ``cache=True`` on its own file, and a cached caller keeps the compiled code of
every callee it was compiled with: an edit to a callee in another file (``fused_expand``, ``fused_layout``, a
plugin kernel) would leave the old code running. Every kernel under ``services/`` and ``common/`` is cached in
``KERNELS/<digest>`` instead: the digest is a SHA-256 over the kernel modules (those that import numba, found by
reading the code) and the project modules they import, transitively. An edit to any of them starts an empty
directory, in which the next process compiles every kernel anew; an unedited tree, copied or installed anywhere,
finds the same directory. ``KERNELS`` is ``$NUMBA_CACHE_DIR/footstep`` when the user set numba's cache
directory, else ``numba`` in the shared cache (``$FOOTSTEP_CACHE_DIR``, else the user cache dir); the ``KEEP``
most recently used key directories stay, older ones are deleted.

``arrange`` runs from ``common/__init__`` and ``services/__init__``, so before any kernel module is imported; it
routes the kernels there once numba is imported, without importing numba itself.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import logging
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

log = logging.getLogger("footstep.kernels")

PACKAGES = ("common", "services")
#: The directory holding the packages: the checkout, or site-packages of an installed wheel.
ROOT = Path(__file__).resolve().parents[2]
#: Key directories kept: the one in use and the most recently used others (a branch switched back to compiles nothing).
KEEP = 4
#: Changes when what the digest reads changes, so an old key can never name new content.
SCHEME = b"footstep kernel sources 1\0"
_KEY = re.compile(r"[0-9a-f]{64}")
_NUMBA_LINE = re.compile(rb"^[ \t]*(import|from)[ \t][^\n]*\bnumba\b", re.M)
_arranged = False


def kernel_modules(root: Path = ROOT) -> list[Path]:
    """The modules of ``root``'s packages that import numba anywhere, sorted."""
    return sorted(p for p, tree in _candidates(root).items() if _imports_numba(tree))


def kernel_sources(root: Path = ROOT) -> list[Path]:
    """The kernel modules and every project module they import at module level, transitively, sorted.

    Compiled code reads only module globals, which module-level imports bind; imports inside functions are not
    followed, so a kernel module's Python helpers do not pull their dependencies into the key."""
    trees = _candidates(root)
    seen: set[Path] = set()
    todo = [p for p, tree in trees.items() if _imports_numba(tree)]
    while todo:
        path = todo.pop()
        if path not in seen:
            seen.add(path)
            tree = trees.get(path) or ast.parse(path.read_bytes())
            todo.extend(_project_imports(tree, path, root))
    return sorted(seen)


def kernel_digest(root: Path = ROOT) -> str:
    """SHA-256 over the relative path and content of each of ``kernel_sources(root)``."""
    h = hashlib.sha256(SCHEME)
    for path in kernel_sources(root):
        data = path.read_bytes()
        h.update(f"{path.relative_to(root).as_posix()}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def kernels_root() -> Path:
    """Where the key directories live: ``$NUMBA_CACHE_DIR/footstep``, else ``numba`` in the shared cache."""
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "footstep"
    from common.runtime.state import cache_root
    return cache_root() / "numba"


def kernel_dir() -> Path:
    """The directory this tree's kernels are cached in."""
    return kernels_root() / kernel_digest()


def prune(base: Path, current: Path) -> list[Path]:
    """Delete the key directories of ``base`` beyond the ``KEEP`` most recently used, ``current`` always kept;
    returns the deleted ones. Anything not named like a key is left alone."""
    others = [p for p in base.iterdir() if p != current and _KEY.fullmatch(p.name) and p.is_dir()]
    others.sort(key=_mtime, reverse=True)
    gone = others[KEEP - 1:]
    for p in gone:
        shutil.rmtree(p, ignore_errors=True)
    return gone


def arrange() -> None:
    """Cache the project's kernels in ``kernel_dir()`` from the moment numba is imported (at once if it is)."""
    global _arranged
    if _arranged:
        return
    _arranged = True
    if "numba" in sys.modules:
        _configure()
    else:
        sys.meta_path.insert(0, _AfterNumbaImport())


def _configure() -> None:
    """Make this tree's key directory (a throw-away one if the cache cannot be written), mark it used, prune its
    siblings and point numba at it."""
    base = kernels_root()
    directory = base / kernel_digest()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        os.utime(directory)
        prune(base, directory)
    except OSError as e:
        directory = Path(tempfile.mkdtemp(prefix="footstep-kernels-"))
        log.warning("kernels: cannot write the kernel cache %s (%s); compiling into %s for this process only",
                    base, e, directory)
    from common.runtime import kernel_locator
    kernel_locator.install(directory, ROOT, PACKAGES)


class _AfterNumbaImport:
    """A meta-path finder that runs ``_configure`` right after numba's own ``__init__`` has run, then leaves
    ``sys.meta_path``. A spec asked for without importing (``importlib.util.find_spec``) changes nothing."""

    def __init__(self) -> None:
        self._finding = False

    def find_spec(self, name: str, path: object = None, target: object = None) -> object:
        """numba's own spec, whose loader configures the cache after running numba's ``__init__``."""
        if name != "numba" or self._finding:
            return None
        self._finding = True
        try:
            spec = importlib.util.find_spec(name)  # the finders after this one
        finally:
            self._finding = False
        if spec is None or spec.loader is None:
            return spec
        run = spec.loader.exec_module

        def exec_module(module: object) -> None:
            run(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            _configure()

        spec.loader.exec_module = exec_module
        return spec


def _candidates(root: Path) -> dict[Path, ast.Module]:
    """The package files with a line that starts an import of numba, parsed (``_imports_numba`` confirms)."""
    out = {}
    for pkg in PACKAGES:
        for path in (root / pkg).rglob("*.py"):
            data = path.read_bytes()
            if b"numba" in data and _NUMBA_LINE.search(data):
                out[path] = ast.parse(data)
    return out


def _imports_numba(tree: ast.Module) -> bool:
    for node in _statements(tree.body, into_functions=True):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "numba" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] == "numba":
            return True
    return False


def _project_imports(tree: ast.Module, path: Path, root: Path) -> list[Path]:
    """The files of the project modules ``path`` (parsed: ``tree``) imports outside its functions."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    package = parts[:-1]
    found = []
    for node in _statements(tree.body, into_functions=False):
        if isinstance(node, ast.Import):
            found += [_module_file(root, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[:len(package) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            for a in node.names:  # a submodule if there is one, else a name the base module defines
                found.append(_module_file(root, f"{base}.{a.name}") or _module_file(root, base))
    return [f for f in found if f is not None]


def _statements(body: list[ast.stmt], into_functions: bool) -> Iterator[ast.stmt]:
    """Every statement of ``body`` and of the blocks nested in it (classes, ``if``, ``try``, ...; functions'
    bodies when ``into_functions``); imports are statements, so expressions need not be visited."""
    todo = list(body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not into_functions:
            continue
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            todo.extend(getattr(node, field, ()))


def _module_file(root: Path, name: str) -> Path | None:
    parts = name.split(".")
    if parts[0] not in PACKAGES:
        return None
    base = root.joinpath(*parts)
    for candidate in (base / "__init__.py", base.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0
