"""Loading a parameter set a request names, off the request's clock: the slow part of a load (building or reading
the set's step tables, compiling its kernels) runs on a thread of its own, into the shared step-table cache, so a
request waits for it only as long as its budget allows and learns what it waits for.

A set counts as ready once one load of it (by name and revision) finished in this process: loading it into the
service's planner then takes what reading the tables back costs. How long a load took is kept beside the tables
(``set_loads.json``), so the next wait is announced with a real estimate.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.pluginlib.params import ParameterSet
from common.runtime.durable import write_atomic

log = logging.getLogger("footstep.planner")

#: The estimate for a set never loaded on this machine: thormang3's first load on 2 cores (building its tables).
DEFAULT_ESTIMATE = 35.0
_MAX_RECORDS = 256
RECORD = "set_loads.json"


@dataclass
class Load:
    """One background load of a set: started, finished (ok or with an error), how long it took."""

    key: tuple[str, int]
    started: float = field(default_factory=time.monotonic)
    done: threading.Event = field(default_factory=threading.Event)
    error: str | None = None
    seconds: float | None = None

    def elapsed(self) -> float:
        return (self.seconds if self.seconds is not None else time.monotonic() - self.started)


class SetLoader:
    """Loads parameter sets on background threads with a planner of their own (``make_planner``), one per set."""

    def __init__(self, make_planner: Callable[[], Any], cache_dir: Path):
        self._make_planner = make_planner
        self._cache_dir = Path(cache_dir)
        self._lock = threading.Lock()
        self._loads: dict[tuple[str, int], Load] = {}
        self._ready: set[tuple[str, int]] = set()

    @staticmethod
    def key(ps: ParameterSet) -> tuple[str, int]:
        return ps.name, int(ps.revision)

    def mark_ready(self, ps: ParameterSet) -> None:
        """A set the service's own planner has loaded (the one it starts with, a hot swap)."""
        with self._lock:
            self._ready.add(self.key(ps))

    def ready(self, ps: ParameterSet) -> bool:
        with self._lock:
            return self.key(ps) in self._ready

    def start(self, ps: ParameterSet, *, retry_failed: bool = True) -> Load:
        """The running (or a new) background load of ``ps``; a failed one is started again if ``retry_failed``."""
        k = self.key(ps)
        with self._lock:
            load = self._loads.get(k)
            if load is not None and (not load.done.is_set() or load.error is None or not retry_failed):
                return load
            load = self._loads[k] = Load(k)
        threading.Thread(target=self._run, args=(ps, load), name=f"load-{ps.name}", daemon=True).start()
        return load

    def _run(self, ps: ParameterSet, load: Load) -> None:
        try:
            self._make_planner().load(ps)
        except Exception as e:
            load.error = f"{type(e).__name__}: {e}"
            log.warning("planner: loading parameter set %s failed: %s", ps.name, load.error)
        else:
            with self._lock:
                self._ready.add(load.key)
        load.seconds = time.monotonic() - load.started
        if load.error is None:
            log.info("planner: parameter set %s loaded in the background in %.1f s", ps.name, load.seconds)
            self._remember(ps.name, load.seconds)
        load.done.set()

    def estimate(self, ps: ParameterSet) -> float:
        """Seconds a load of ``ps`` takes here: the last one's, else ``DEFAULT_ESTIMATE``."""
        return float(load_times(self._cache_dir).get(ps.name, DEFAULT_ESTIMATE))

    def _remember(self, name: str, seconds: float) -> None:
        record_load_time(self._cache_dir, name, seconds)


def load_times(cache_dir: Path) -> dict[str, float]:
    """Seconds the last load of each set took on this machine (``cache_dir/set_loads.json``)."""
    try:
        data = json.loads((Path(cache_dir) / RECORD).read_text(encoding="utf-8"))
        return {str(k): float(v) for k, v in data.items()} if isinstance(data, dict) else {}
    except (OSError, ValueError, TypeError):
        return {}


def record_load_time(cache_dir: Path, name: str, seconds: float) -> None:
    """Keep how long loading set ``name`` took, for the next wait's estimate (best effort)."""
    rec = load_times(cache_dir)
    rec[name] = round(seconds, 2)
    while len(rec) > _MAX_RECORDS:
        rec.pop(next(iter(rec)))
    try:
        write_atomic(Path(cache_dir) / RECORD, json.dumps(rec, sort_keys=True).encode())
    except OSError as e:
        log.debug("planner: could not record the load time of %s: %s", name, e)
