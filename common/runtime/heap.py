"""Giving the C heap's free pages back to the system.

glibc keeps what a long-running, multithreaded process frees in its arenas (one per thread that allocated: a
service's request pool, its worker, numpy's per-request arrays below the mmap threshold), so a service's resident
memory follows the busiest moment of each thread and never comes down. ``malloc_trim(0)`` hands the free pages of
every arena back (measured on the planner over a long walk: 75-96 MB back, in 3-11 ms).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

_lock = threading.Lock()
_trim = None
_looked = False


def _malloc_trim():
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS)."""
    global _trim, _looked
    with _lock:
        if not _looked:
            _looked = True
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                fn = libc.malloc_trim
                fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
                _trim = fn
            except (OSError, AttributeError):
                _trim = None
    return _trim


def release_free_heap() -> bool:
    """Return the free pages of every malloc arena to the system; False where the C library cannot."""
    fn = _malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True


@dataclass
class HeapTrims:
    """How often a service gave its free heap back, and how long that took (for its status); ``pending`` says
    that memory was freed since (set by whoever freed it)."""

    count: int = 0
    pending: bool = False
    last_ms: float = 0.0
    total_ms: float = 0.0

    def release(self) -> bool:
        """``release_free_heap`` once, counted and timed."""
        self.pending = False
        t0 = time.perf_counter()
        if not release_free_heap():
            return False
        ms = 1e3 * (time.perf_counter() - t0)
        self.count += 1
        self.last_ms = ms
        self.total_ms += ms
        return True

    def marking(self, handler: Callable[..., Any]) -> Callable[..., Any]:
        """``handler``, after which ``pending`` is set: what it freed (on a pool thread, into that thread's malloc
        arena) is for the idle worker to give back."""
        def run(*args: Any) -> Any:
            try:
                return handler(*args)
            finally:
                self.pending = True
        return run

    def to_dict(self) -> dict[str, float | int]:
        return {"trims": self.count, "last_ms": round(self.last_ms, 2), "total_ms": round(self.total_ms, 1)}
