"""Supervised worker threads and fault counting at message boundaries.

A service's background threads (fusion, planning, walking) run under a ``Supervisor``. When one ends by an
exception, or returns while the service is not stopping, the supervisor either restarts it in place (within a
budget) or declares the service failed: it logs one clear line, calls ``on_fail`` (the service drops its
liveliness token and stops) and the process then exits with ``EXIT_WORKER_DIED`` so a launcher restarts it.

A worker that hangs instead of dying is caught too: it marks each unit of work with ``Supervisor.busy(name,
limit, what)``, and a watchdog thread fails the service (same exit code) when one runs past its limit. A hung
thread cannot be stopped from outside, so a restart of the process is the only way out.

Exceptions from a single message are caught at the message boundary (``Faults.boundary``), counted per key
and reported (``Faults.snapshot``, shown in status replies); they never end a loop.
"""
from __future__ import annotations

import collections
import contextlib
import logging
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger("footstep.supervise")

EXIT_WORKER_DIED = 70  # EX_SOFTWARE: an internal error ended the service
MAX_ERROR_TEXT = 200


def _short(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= MAX_ERROR_TEXT else text[:MAX_ERROR_TEXT] + "..."


def _stack_of(thread: threading.Thread | None) -> str:
    """Where ``thread`` is stuck (its current Python stack), for the log line of a hung worker."""
    frame = sys._current_frames().get(thread.ident) if thread is not None and thread.ident else None
    return "".join(traceback.format_stack(frame)) if frame is not None else "(no stack)"


class Faults:
    """Counts exceptions caught at message boundaries, per place, and remembers the last one."""

    def __init__(self, service: str, log_every: float = 10.0):
        self.service = service
        self._lock = threading.Lock()
        self._counts: collections.Counter[str] = collections.Counter()
        self._last: dict[str, Any] | None = None
        self._logged: dict[str, float] = {}
        self._log_every = log_every

    def record(self, where: str, exc: BaseException) -> None:
        """Count ``exc`` at ``where``; the traceback is logged at most once per ``log_every`` s per place."""
        now = time.monotonic()
        with self._lock:
            self._counts[where] += 1
            self._last = {"where": where, "error": _short(exc), "time": time.time()}
            quiet = now - self._logged.get(where, -1e9) < self._log_every
            if not quiet:
                self._logged[where] = now
        if quiet:
            log.error("%s: a message on %s failed: %s (traceback logged at most every %g s)", self.service, where,
                      _short(exc), self._log_every)
            return
        log.error("%s: a message on %s failed (%d so far):\n%s", self.service, where, self._counts[where],
                  "".join(traceback.format_exception(exc)))

    @contextlib.contextmanager
    def boundary(self, where: str) -> Iterator[None]:
        """Run one message's work; any exception is recorded and swallowed so the loop goes on."""
        try:
            yield
        except Exception as e:  # the one place a message's bug is allowed to stop: here
            self.record(where, e)

    def count(self, where: str | None = None) -> int:
        with self._lock:
            return self._counts[where] if where else sum(self._counts.values())

    def snapshot(self) -> dict[str, Any]:
        """``{total, by_key, last}`` for status replies."""
        with self._lock:
            return {"total": sum(self._counts.values()), "by_key": dict(self._counts),
                    "last": dict(self._last) if self._last else None}


@dataclass
class Worker:
    """One supervised thread and what happened to it."""

    name: str
    target: Callable[[], None]
    restart: bool
    thread: threading.Thread | None = None
    restarts: int = 0
    state: str = "starting"
    last_error: str | None = None
    deaths: collections.deque = field(default_factory=lambda: collections.deque(maxlen=16))
    busy: tuple[float, float, str] | None = None  # (monotonic start, limit s, what) of the unit of work it runs


class Supervisor:
    """Starts worker threads and reacts when one dies: restart in place, or fail the service."""

    def __init__(self, service: str, stopping: Callable[[], bool], on_fail: Callable[[str], None],
                 max_restarts: int = 5, window: float = 60.0):
        self.service = service
        self._stopping = stopping
        self._on_fail = on_fail
        self.max_restarts = max_restarts
        self.window = window
        self._workers: dict[str, Worker] = {}
        self._lock = threading.Lock()
        self.failure: str | None = None
        self._watchdog: threading.Thread | None = None

    def start(self, name: str, target: Callable[[], None], *, restart: bool = False) -> threading.Thread:
        """Run ``target`` (a loop that returns only when the service stops) on a supervised daemon thread."""
        w = Worker(name, target, restart)
        with self._lock:
            if name in self._workers:
                raise ValueError(f"a worker named {name!r} already runs")
            self._workers[name] = w
        return self._launch(w)

    @contextlib.contextmanager
    def busy(self, name: str, limit: float, what: str) -> Iterator[None]:
        """Mark one unit of work of worker ``name``: if it runs longer than ``limit`` seconds the worker counts
        as hung and the service fails (the watchdog checks about twice a second)."""
        w = self._workers.get(name)
        if w is None:
            raise KeyError(f"no worker named {name!r}")
        w.busy = (time.monotonic(), float(limit), what)
        self._ensure_watchdog()
        try:
            yield
        finally:
            w.busy = None

    def _ensure_watchdog(self) -> None:
        with self._lock:
            if self._watchdog is None:
                self._watchdog = threading.Thread(target=self._watch_loop, name=f"{self.service}-watchdog",
                                                  daemon=True)
                self._watchdog.start()

    def _watch_loop(self) -> None:
        while self.failure is None and not self._stopping():
            now = time.monotonic()
            for w in list(self._workers.values()):
                b = w.busy
                if b is not None and now - b[0] > b[1]:
                    w.state = "hung"
                    w.last_error = f"hung: {b[2]} has run for {now - b[0]:.1f} s (limit {b[1]:g} s)"
                    log.critical("%s: worker %s %s\n%s", self.service, w.name, w.last_error, _stack_of(w.thread))
                    self.fail(f"worker {w.name} {w.last_error}")
                    return
            time.sleep(0.5)

    def watch(self, name: str, thread: threading.Thread) -> threading.Thread:
        """Supervise a thread somebody else started: its end while the service runs fails the service."""
        return self.start(name, thread.join)

    def _launch(self, w: Worker) -> threading.Thread:
        t = threading.Thread(target=self._body, args=(w,), name=w.name, daemon=True)
        w.thread, w.state = t, "running"
        t.start()
        return t

    def _body(self, w: Worker) -> None:
        try:
            w.target()
            if self._stopping():
                w.state = "stopped"
                return
            reason = "returned while the service was running"
        except BaseException as e:
            if self._stopping():
                w.state = "stopped"
                return
            reason = f"died: {_short(e)}"
            log.critical("%s: worker %s %s\n%s", self.service, w.name, reason, traceback.format_exc())
        w.last_error = reason
        now = time.monotonic()
        w.deaths.append(now)
        recent = sum(1 for t in w.deaths if now - t <= self.window)
        if w.restart and recent <= self.max_restarts:
            w.restarts += 1
            log.error("%s: worker %s %s; restarting it in place (restart %d)", self.service, w.name, reason,
                      w.restarts)
            time.sleep(min(0.05 * 2 ** recent, 2.0))
            if not self._stopping():
                self._launch(w)
            return
        w.state = "dead"
        self.fail(f"worker {w.name} {reason}")

    def fail(self, reason: str) -> None:
        """Declare the service failed (once): log it and hand over to ``on_fail``."""
        with self._lock:
            if self.failure is not None:
                return
            self.failure = reason
        log.critical("%s: FAILED, exiting with code %d so it is restarted: %s", self.service, EXIT_WORKER_DIED,
                     reason)
        self._on_fail(reason)

    def alive(self, name: str) -> bool:
        w = self._workers.get(name)
        return bool(w and w.thread and w.thread.is_alive())

    def thread(self, name: str) -> threading.Thread | None:
        w = self._workers.get(name)
        return w.thread if w else None

    def snapshot(self) -> dict[str, Any]:
        """``{name: {state, restarts, last_error}}`` for status replies."""
        with self._lock:
            now = time.monotonic()
            return {n: {"state": w.state if w.state != "running" or (w.thread and w.thread.is_alive()) else "dead",
                        "restarts": w.restarts, "last_error": w.last_error,
                        "busy_s": None if w.busy is None else round(now - w.busy[0], 3)}
                    for n, w in self._workers.items()}

    def join(self, timeout: float = 5.0) -> None:
        """Wait for every worker to end (after the service was told to stop)."""
        deadline = time.monotonic() + timeout
        for w in list(self._workers.values()):
            if w.thread is not None and w.thread is not threading.current_thread():
                w.thread.join(max(0.0, deadline - time.monotonic()))
