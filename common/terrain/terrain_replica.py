"""A local replica of the terrain service's map: applies versioned tile updates, resyncs from the snapshot on a gap.

The planner (or any client) keeps one per process: ``TerrainReplica(session, "footstep")``. Updates arrive on
``{ns}/terrain/update``; a missed version, a new ``map_id`` (map replaced) or a late start triggers a query of
``{ns}/terrain/map`` (incremental when the map_id still matches, otherwise a full snapshot). A restarted service
keeps its map_id and versions but has a new ``run_id``: a replica at its version goes on without a resync; one
that is ahead (updates lost in a crash) takes a full snapshot. A rolling map's window moves in whole tiles: an
update (or an incremental snapshot) with another origin shifts the replica's arrays first (ElevationMap.move), as
the service did; one it cannot follow is answered with a full snapshot. A replica made with ``remember`` keeps a
coarse memory of the cells a moving window drops (common.terrain.ground_memory), across full snapshots of the
same map, for a body path over ground the window has left.
"""
from __future__ import annotations

import collections
import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from common.model import codec
from common.terrain.ground_memory import GroundMemory
from common.terrain.terrain_map import ElevationMap

log = logging.getLogger("footstep.terrain_replica")


class TerrainReplica:
    """A thread-safe, self-healing copy of the terrain map fed by a Zenoh session."""

    def __init__(self, session: zenoh.Session, namespace: str = "footstep", *, query_timeout: float = 5.0,
                 retry_interval: float = 0.5, max_pending: int = 64,
                 on_update: Callable[[ElevationMap], None] | None = None, remember: bool = False):
        self.session = session
        self.ns = namespace.strip("/")
        self.query_timeout = query_timeout
        self.retry_interval = retry_interval
        self.on_update = on_update
        self.remember = remember
        self.lock = threading.RLock()
        self._map: ElevationMap | None = None
        self._lent = False  # the live map was handed out by shared_snapshot(): copy it before changing it
        self._readers = 0   # leases (``lease``) of the live map not returned yet: copy it before changing it
        self._changed = threading.Condition(self.lock)
        self._pending: collections.deque = collections.deque(maxlen=max_pending)
        self._overflow = False
        self._need_resync = True
        self._full_resync = False
        self._run_id: str | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.stats = {"updates_applied": 0, "resyncs": 0, "gaps": 0, "errors": 0}
        self._sub = session.declare_subscriber(self._key("terrain/update"), self._on_sample)
        self._thread = threading.Thread(target=self._run, name="terrain-replica", daemon=True)
        self._thread.start()
        self._wake.set()

    def _key(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}" if self.ns else suffix

    # ------------------------------------------------------------------ accessors
    @property
    def map(self) -> ElevationMap | None:
        """The live map (mutated in place by updates: hold ``lock`` for a consistent read, or use snapshot())."""
        return self._map

    @property
    def version(self) -> int:
        """The local map version, -1 before the first sync."""
        with self.lock:
            return -1 if self._map is None else self._map.version

    @property
    def map_id(self) -> str | None:
        with self.lock:
            return None if self._map is None else self._map.map_id

    def snapshot(self) -> ElevationMap | None:
        """A deep copy of the current map that later updates do not touch (None before the first sync)."""
        with self.lock:
            return None if self._map is None else self._map.copy()

    def shared_snapshot(self) -> ElevationMap | None:
        """The current map without copying it, for readers that never write to it (the planner): the replica
        copies it before its next change instead (on its own thread, once per change), so a request never waits
        for a copy of the whole map. None before the first sync."""
        with self.lock:
            if self._map is not None:
                self._lent = True
            return self._map

    @contextlib.contextmanager
    def lease(self) -> Iterator[ElevationMap | None]:
        """The current map without copying it, for as long as the ``with`` block runs (None before the first sync):
        an update that comes meanwhile is applied to a copy, which then becomes the live map, so the reader's map
        never changes under it. A map no reader holds is updated in place: no copy of the whole map per update."""
        with self.lock:
            m = self._map
            if m is not None:
                self._readers += 1
        try:
            yield m
        finally:
            if m is not None:
                with self.lock:
                    if self._map is m:
                        self._readers -= 1

    def _held(self) -> bool:
        """Whether a reader may be reading the live map (hold ``lock``)."""
        return self._lent or self._readers > 0

    def _own(self) -> ElevationMap:
        """The live map, copied first if a reader may hold it (hold ``lock``)."""
        if self._held():
            self._map = self._map.copy()
            self._lent = False
            self._readers = 0
        return self._map

    def wait_for_version(self, version: int, timeout: float = 5.0, map_id: str | None = None) -> bool:
        """Block until the local map reaches `version` (of `map_id`, if given); False on timeout."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                m = self._map
                if m is not None and m.version >= version and (map_id is None or m.map_id == map_id):
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)

    def wait_for_map(self, timeout: float = 5.0) -> bool:
        """Block until a first map is there."""
        return self.wait_for_version(0, timeout)

    def close(self) -> None:
        """Stop the worker and undeclare the subscriber."""
        self._stop.set()
        self._wake.set()
        try:
            self._sub.undeclare()
        except Exception:
            pass
        self._thread.join(timeout=2.0)

    # ------------------------------------------------------------------ internals
    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(self._pending) == self._pending.maxlen:
            self._overflow = True
        self._pending.append((sample.payload.to_bytes(), str(sample.encoding)))
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.retry_interval)
            self._wake.clear()
            if self._stop.is_set():
                break
            if self._overflow:
                self._overflow = False
                self._pending.clear()
                self._need_resync = True
            while self._pending and not self._stop.is_set():
                payload, enc = self._pending.popleft()
                try:
                    update, _ = codec.decode(payload, enc)
                    self._handle(update)
                except Exception as e:
                    self.stats["errors"] += 1
                    log.warning("terrain replica: bad update dropped (%s)", e)
                    self._need_resync = True
            if self._need_resync:
                self._resync()

    def _handle(self, update: dict[str, Any]) -> None:
        with self.lock:
            m = self._map
            if m is None or update["map_id"] != m.map_id:
                self._need_resync = True
                return
            v, base = int(update["version"]), int(update["base_version"])
            run = update.get("run_id")
            if run is not None and self._run_id is not None and run != self._run_id:
                if base == m.version or (v == m.version and not update.get("tiles")):
                    self._run_id = run  # the restarted service goes on from our version: no gap
                else:
                    self.stats["gaps"] += 1
                    self._need_resync = self._full_resync = True
                    return
            if v <= m.version and base <= m.version and not update.get("tiles"):
                return
            if v <= m.version:
                return
            if base != m.version:
                self.stats["gaps"] += 1
                self._need_resync = True
                return
            in_place = not self._held()
            if in_place:
                if not self._apply(m, update):
                    return
                self._swap(m)
        if in_place:
            self._notify()
            return
        # a reader holds the live map: the update goes into a copy made outside the lock (this thread alone writes
        # the map, so it cannot change meanwhile), and requests never wait for a copy of the whole map
        fresh = m.copy()
        if not self._apply(fresh, update):
            return
        with self.lock:
            self._swap(fresh)
        self._notify()

    def _apply(self, m: ElevationMap, update: dict[str, Any]) -> bool:
        """Write ``update`` into ``m``; False (and a full snapshot asked for) when it does not fit the map."""
        try:
            m.apply_tiles(update)
        except ValueError as e:
            log.info("terrain replica: %s; taking a full snapshot", e)
            self._need_resync = self._full_resync = True
            return False
        return True

    def _swap(self, m: ElevationMap) -> None:
        """``m`` (updated) is the live map now, lent to nobody yet (hold ``lock``)."""
        if m is not self._map:
            self._map, self._lent, self._readers = m, False, 0
        self.stats["updates_applied"] += 1
        self._changed.notify_all()

    def _resync(self) -> None:
        with self.lock:
            m = self._map
            full = m is None or self._full_resync
            request = {} if full else {"since_version": int(m.version), "map_id": m.map_id}
        try:
            reply = self._query(request)
        except Exception as e:
            log.debug("terrain replica: snapshot query failed (%s)", e)
            return
        if reply is None:
            return
        with self.lock:
            m = self._map
            if m is not None and reply["map_id"] == m.map_id and not reply.get("full") \
                    and int(reply["base_version"]) == m.version:
                if int(reply["version"]) > m.version:
                    try:
                        self._own().apply_tiles(reply)  # follows a moved window
                    except ValueError as e:  # a grid this map cannot follow: take the whole snapshot next
                        log.info("terrain replica: %s; taking a full snapshot", e)
                        self._full_resync = True
                        return
            else:
                self._map = self._with_memory(ElevationMap.from_update(reply), m)
                self._lent, self._readers = False, 0  # the old map's leases end on the old map
            self._run_id = reply.get("run_id", self._run_id)
            self.stats["resyncs"] += 1
            self._need_resync = self._full_resync = False
            self._changed.notify_all()
        self._notify()

    def _with_memory(self, new: ElevationMap, old: ElevationMap | None) -> ElevationMap:
        """``new`` with the old map's ground memory when it is the same map (a fresh one when not), if remembering."""
        if not self.remember:
            return new
        if old is not None and old.map_id == new.map_id and old.memory is not None \
                and abs(old.resolution - new.resolution) <= 1e-12:
            new.memory = old.memory.copy() if self._held() else old.memory  # a reader may read the old one
        else:
            (x0, x1), (y0, y1) = new.x_range, new.y_range
            new.memory = GroundMemory.around(0.5 * (x0 + x1), 0.5 * (y0 + y1), new.resolution)
        return new

    def _query(self, request: dict[str, Any]) -> dict[str, Any] | None:
        replies = self.session.get(self._key("terrain/map"), payload=codec.encode(request),
                                   encoding=zenoh.Encoding(codec.ENCODING_MSGPACK), timeout=self.query_timeout)
        for r in replies:
            if r.ok is not None:
                obj, _ = codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))
                return obj
        return None

    def _notify(self) -> None:
        if self.on_update is not None:
            try:
                self.on_update(self._map)
            except Exception:
                log.warning("terrain replica: on_update callback failed", exc_info=True)
