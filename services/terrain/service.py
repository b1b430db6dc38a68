"""The terrain service: the thin Zenoh shell around the fusion pipeline and the elevation map.

Scans arrive on ``{ns}/terrain/points`` into a bounded queue (oldest dropped and counted under overload); one
worker fuses them, publishes the changed cells on ``{ns}/terrain/update`` and answers ``{ns}/terrain/map``,
``{ns}/terrain/query``, ``{ns}/terrain/save``, ``{ns}/terrain/load`` and ``{ns}/terrain/status``. The map is
saved in the state directory periodically and on stop, and reloaded at start (same map id, versions go on).
"""
from __future__ import annotations

import collections
import logging
import os
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import yaml
import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.schemas import validate
from common.pluginlib.config import raw_plugin_sets
from common.pluginlib.params import ParameterSet, deep_merge
from common.pluginlib.plugins import PluginDatabase, PluginError, PluginManager, parse_plugin_set
from common.runtime import guard
from common.runtime.service import Service
from common.runtime.state import service_dir
from common.terrain.terrain_map import ElevationMap
from services.terrain import messages
from services.terrain.config import DEFAULT_CONFIG, load_config
from services.terrain.map_store import MapStore, load_map, save_map  # noqa: F401 (load_map, save_map: API)
from services.terrain.pipeline import Pipeline, PointCloudError, warm_up
from services.terrain.plugins import TerrainPlugin, register
from services.terrain.rerun_view import TerrainView
from services.terrain.rolling import RollingWindow

log = logging.getLogger("footstep.terrain")

# One scan holding the fusion worker this long means it hangs (a scan takes milliseconds; numba compiles its
# kernels once at start, before the worker runs).
SCAN_HANG_LIMIT = 60.0


class TerrainService:
    """Owns the map, the pipeline (from the active plugin set) and the Zenoh entities."""

    def __init__(self, opts: Any, *, config: str | os.PathLike = DEFAULT_CONFIG, map_file: str | None = None,
                 state_dir: str | os.PathLike | None = None, session: zenoh.Session | None = None,
                 resume_map: bool = False):
        warm_up()  # compile the fusion kernels before the first scan can arrive
        self.svc = Service("terrain", opts, session=session)
        self.sets, self.defaults = load_config(config)
        self.db = register(PluginDatabase())
        self.pm = PluginManager(self.db)
        if state_dir is None:
            state_dir = Path(map_file).parent if map_file else service_dir("terrain", self.svc.ns)
        self.store = MapStore(state_dir, map_file)
        self.run_id = uuid.uuid4().hex[:16]  # tells replicas that a restarted service may have lost updates
        self.lock = threading.RLock()
        self._save_lock = threading.Lock()
        self._saved_key: tuple[str, int] | None = None  # (map id, version) of what the durable file holds
        self.restored: dict[str, Any] | None = None  # where the map being served came from, when not from scans
        self.snapshot: dict[str, Any] | None = None  # a stale map set aside at a cold start
        self._queue: collections.deque = collections.deque()
        self._queue_cv = threading.Condition()
        self._pending_params: ParameterSet | None = None
        self.metrics = {"scans_received": 0, "scans_fused": 0, "dropped_scans": 0, "rejected_scans": 0,
                        "empty_scans": 0, "nonfinite_points": 0, "outside_points": 0, "last_error": "",
                        "last_latency_ms": 0.0, "last_points_in": 0, "last_points_kept": 0, "updated": 0.0,
                        "moves": 0}
        self.params = self.defaults
        self.pipeline: Pipeline | None = None
        self.map: ElevationMap | None = None
        self.window: RollingWindow | None = None  # None: a fixed world window
        self._sensor_xy = (0.0, 0.0)  # where the last scan was taken: a new rolling window is centred there
        self._apply_params(self.defaults)
        self.svc.running_set("terrain", self.defaults)
        self._restore(resume_map)
        self._map_req = messages.request_validator("map_request")
        self._file_req = messages.request_validator("file_request")
        self.view = TerrainView.from_params(self.svc.rr, self.params)
        self.svc.subscribe("terrain/points", self._on_points, raw=True)
        self.svc.queryable("terrain/map", self._on_map)
        self.svc.queryable("terrain/query", self._on_query, schema="terrain_query", concurrent=True)
        self.svc.queryable("terrain/save", self._on_save)
        self.svc.queryable("terrain/load", self._on_load)
        self.svc.queryable("terrain/clear", self._on_clear, schema="terrain_clear")
        self.svc.queryable("terrain/status", lambda req, q: self.status())
        self.svc.on_param_set("terrain", self._on_params)
        self._worker = self.svc.worker("terrain-fuse", self._run_worker)
        self._beat = threading.Thread(target=self._run_heartbeat, name="terrain-heartbeat", daemon=True)
        self._beat.start()
        self._saver = self.svc.worker("terrain-save", self._run_saver, restart=True)

    # ------------------------------------------------------------------ restore at start
    def _restore(self, resume: bool) -> None:
        """Continue the durable map after a restart within ``terrain/resume_window`` of its last save (or with
        ``resume``); after a cold start begin empty and keep it as the snapshot ``maps/previous``: after a reboot
        the robot's world frame is rarely the one the map was built in, and a stale surface is a ghost obstacle,
        or ground where there is now a hole."""
        path = self.store.durable_path
        try:
            saved = self.store.load_durable()
        except (OSError, ValueError, KeyError) as e:
            log.warning("terrain: could not load %s: %s", path, e)
            return
        if saved is None:
            return
        saved_at = self.store.saved_at() or time.time()
        age = max(0.0, time.time() - saved_at)
        window = float(self.params.get("terrain/resume_window", 60.0))
        cells = messages.known_cells(saved)
        if resume or age <= window:
            self.map = saved
            self._saved_key = (saved.map_id, int(saved.version))
            self.restored = {"from": str(path), "saved_at": saved_at, "cells": cells, "map_id": saved.map_id,
                             "version": int(saved.version), "origin": list(saved.origin),
                             "why": "--resume-map" if resume and age > window
                             else f"saved {age:.0f} s ago, within terrain/resume_window ({window:g} s)"}
            log.info("terrain: map %s version %d (%d cells, saved %.0f s ago) continued from %s", saved.map_id,
                     saved.version, cells, age, path)
            return
        try:
            kept = self.store.keep_as_snapshot("previous")
        except OSError as e:
            log.error("terrain: could not keep the stale map %s as maps/previous: %s; starting empty", path, e)
            return
        self.snapshot = {"name": "previous", "path": str(kept), "saved_at": saved_at, "cells": cells,
                         "map_id": saved.map_id, "version": int(saved.version), "origin": list(saved.origin)}
        log.warning("terrain: the map in %s was saved %.0f s ago, past terrain/resume_window (%g s): starting "
                    "empty; it is kept as maps/previous (terrain/load {name: previous} or --resume-map brings "
                    "it back)", path, age, window)

    # ------------------------------------------------------------------ parameters and plugins
    def _plugin_set(self, name: str) -> list:
        sets = dict(self.sets)
        try:
            sets.update({k: v for k, v in raw_plugin_sets().items() if k not in sets})
        except (OSError, PluginError, yaml.YAMLError):
            pass
        if name not in sets and name == "default":
            name = "terrain_default"
        if name not in sets:
            raise PluginError(f"unknown terrain plugin set {name!r} (known: {', '.join(sorted(sets))})")
        return parse_plugin_set(sets[name], self.db, sets, name)

    def _apply_params(self, ps: ParameterSet) -> None:
        """Load the set's plugins and parameters; a new resolution, tile size or extent (a fixed window's, or a
        rolling one's size) starts a new (empty) map."""
        merged = ParameterSet(ps.name, deep_merge(self.defaults.data, ps.data), ps.revision)
        self.pm.load_set(self._plugin_set(merged.plugin_set), merged.plugin_set, merged)
        stages = self.pm.get_plugins(TerrainPlugin)
        pipeline = Pipeline(stages, int(merged.get("terrain/max_points", 2_000_000)))
        res = float(merged.get("terrain/resolution", 0.02))
        xr = tuple(float(v) for v in merged.get("terrain/map/x_range", [-4.0, 12.0]))
        yr = tuple(float(v) for v in merged.get("terrain/map/y_range", [-6.0, 6.0]))
        tile = int(merged.get("terrain/tile_size", 64))
        window = RollingWindow.from_params(merged)
        with self.lock:
            m = self.map
            if window is not None:
                if m is None or not window.fits(m, res, tile):
                    self.map = window.empty_map(res, tile, *self._sensor_xy)
            elif m is None or abs(m.resolution - res) > 1e-12 or m.tile_size != tile \
                    or (m.x_range[0], m.y_range[0]) != (xr[0], yr[0]) \
                    or m.shape != ElevationMap.empty(res, xr, yr, tile).shape:
                self.map = ElevationMap.empty(res, xr, yr, tile)
            self.window = window
            self.pipeline = pipeline
            self.params = merged
        self.queue_size = max(1, int(merged.get("terrain/queue_size", 4)))
        self.max_points = pipeline.max_points
        self.max_payload = self.max_points * 24 + 65536
        self.heartbeat = float(merged.get("terrain/heartbeat", 1.0))
        self.save_period = max(0.1, float(merged.get("terrain/save_period", 2.0)))

    def _on_params(self, ps: ParameterSet) -> None:
        with self._queue_cv:
            self._pending_params = ps
            self._queue_cv.notify()

    # ------------------------------------------------------------------ scans
    def _on_points(self, sample: zenoh.Sample) -> None:
        size = len(sample.payload)
        with self._queue_cv:
            self.metrics["scans_received"] += 1
            if size > self.max_payload:
                self.metrics["rejected_scans"] += 1
                self.metrics["last_error"] = (f"a {size}-byte scan exceeds {self.max_payload} bytes "
                                              f"({self.max_points} float64 points)")
                return
            while len(self._queue) >= self.queue_size:
                self._queue.popleft()
                self.metrics["dropped_scans"] += 1
            self._queue.append((sample.payload.to_bytes(), str(sample.encoding), time.perf_counter()))
            self._queue_cv.notify()

    def _run_worker(self) -> None:
        while not self.svc.stopping:
            with self._queue_cv:
                while not self._queue and self._pending_params is None and not self.svc.stopping:
                    self._queue_cv.wait(0.2)
                params, self._pending_params = self._pending_params, None
                item = self._queue.popleft() if self._queue else None
            if params is not None:
                try:
                    self._apply_params(params)
                    self.svc.report_applied("terrain", params, True)
                except Exception as e:
                    self.metrics["last_error"] = f"parameter set {params.name!r} rejected: {e}"
                    self.svc.report_applied("terrain", params, False, f"{type(e).__name__}: {e}")
            if item is not None:
                with self.svc.faults.boundary("terrain/points"), \
                        self.svc.busy("terrain-fuse", SCAN_HANG_LIMIT, "fusing a point cloud"):
                    self._process(*item)

    def _process(self, payload: bytes, encoding: str, t_arrival: float) -> None:
        try:
            msg, _ = guard.decode_payload(payload, encoding, limit=self.max_payload, key=self.svc.key("terrain/points"))
            if not isinstance(msg, dict):
                raise PointCloudError("a point cloud message must be a map")
            validate("terrain_points", msg)
            points = codec.unpack_array(msg["points"], name="points")
            with self.lock:
                before = self.map.version
                report = self.pipeline.process(self.map, points, msg["origin"], msg.get("stamp"),
                                               messages.heading(msg), msg.get("footprint"), self.window)
                update = self.map.tile_update(before) if self.map.version != before else None
                self._sensor_xy = (float(msg["origin"][0]), float(msg["origin"][1]))
        except (ServiceError, PointCloudError, ValueError, KeyError, TypeError) as e:
            self.metrics["rejected_scans"] += 1
            self.metrics["last_error"] = str(e)
            log.warning("terrain: scan rejected: %s", e)
            return
        st = report.stats
        self.metrics["nonfinite_points"] += int(st.get("nonfinite", 0))
        self.metrics["outside_points"] += int(st.get("outside_map", 0))
        if report.points_in - int(st.get("nonfinite", 0)) == 0:
            self.metrics["empty_scans"] += 1
        self.metrics["scans_fused"] += 1
        self.metrics["moves"] += int(st.get("moved", 0))
        if update is not None:
            update.update(stamp=time.time(), run_id=self.run_id, rolling=self.window is not None)
            payload = codec.encode(update)
            self.svc.publisher("terrain/update").put(payload, encoding=zenoh.Encoding(codec.ENCODING_MSGPACK))
            self.metrics["last_update_bytes"] = len(payload)
        latency = (time.perf_counter() - t_arrival) * 1000.0
        self.metrics.update(last_latency_ms=latency, last_fuse_ms=report.duration_ms,
                            last_points_in=report.points_in, last_points_kept=report.points_kept)
        if update is not None:
            self.metrics["updated"] = time.time()  # the map's age, for footstep status
        self.view.scan(self.map, self.lock, report, latency, self.metrics["dropped_scans"])

    def _run_heartbeat(self) -> None:
        while not self.svc.wait(self.heartbeat):
            self._beat_now()

    def _beat_now(self) -> None:
        """Publish the map's identity and version (no tiles): a replica of another map id resyncs."""
        try:
            with self.lock:
                beat = self.map.geometry()
                beat.update(version=int(self.map.version), base_version=int(self.map.version), full=False,
                            tiles=[], stamp=time.time(), run_id=self.run_id, rolling=self.window is not None)
            self.svc.publish("terrain/update", beat)
        except Exception as e:
            log.debug("terrain: heartbeat failed: %s", e)

    # ------------------------------------------------------------------ queries
    def _on_map(self, req: Any, query: zenoh.Query) -> dict:
        err = next(iter(self._map_req.iter_errors(req)), None)
        if err is not None:
            raise ServiceError(ErrorCode.INVALID_REQUEST, err.message)
        with self.lock:
            m = self.map
            since = int(req.get("since_version", 0))
            if req.get("map_id") != m.map_id or since > m.version:
                since = 0
            out = m.tile_update(since)
        out.update(stamp=time.time(), run_id=self.run_id, rolling=self.window is not None)
        return out

    def _on_query(self, req: dict, query: zenoh.Query) -> dict:
        pos = messages.positions(req["positions"])
        fields = req.get("fields") or ["height", "normal", "known"]
        as_list = req.get("format") == "list"
        with self.lock:
            m = self.map
            out: dict[str, Any] = {"version": int(m.version), "map_id": m.map_id}
            if "height" in fields:
                out["height"] = m.heights_at(pos)
            if "normal" in fields:
                out["normal"] = m.normals_at(pos)
            if "known" in fields:
                out["known"] = m.known_at(pos)
            if "support" in fields:
                yaw = req.get("yaw", 0.0)
                yaw = codec.unpack_array(yaw, name="yaw") if isinstance(yaw, dict) else np.asarray(yaw, float)
                yaw = np.broadcast_to(np.asarray(yaw, float).reshape(-1) if np.ndim(yaw) else yaw, (len(pos),))
                fs = req.get("foot_size", [0.26, 0.14])
                fp = m.align_feet(pos[:, 0], pos[:, 1], yaw, foot_size=(fs[0], fs[1]),
                                  clearance=float(req.get("clearance", 0.02)),
                                  max_intrusion=float(req.get("max_intrusion", 0.01)))
                out["support"] = {"z": fp.z, "roll": fp.roll, "pitch": fp.pitch, "normal": fp.normal,
                                  "support": fp.support, "max_intrusion": fp.max_intrusion,
                                  "unknown_fraction": fp.unknown_fraction, "valid_center": fp.valid_center}
        return messages.listify(out) if as_list else out

    def _on_save(self, req: Any, query: zenoh.Query) -> dict:
        """Save the map under a name in the state directory (no name: the durable map, now)."""
        name = self._name_arg(req)
        if name is None:
            version = self.save_now()
            return {"name": None, "version": version, "map_id": self.map.map_id}
        path = self.store.named_path(name)
        with self.lock:
            m = self.map.copy()
        self.store.save_named(m, name)
        return {"name": path.stem, "version": int(m.version), "map_id": m.map_id}

    def _on_load(self, req: Any, query: zenoh.Query) -> dict:
        """Replace the map by one saved under a name; it gets a new map id, so replicas resync."""
        name = self._name_arg(req)
        if name is None:
            raise ServiceError(ErrorCode.INVALID_REQUEST, "name the map to load (see terrain/status: maps)", "/name")
        m = self.store.load_named(name)
        m.map_id = uuid.uuid4().hex[:16]
        path = self.store.named_path(name)
        with self.lock:
            self.map = m
            self.restored = {"from": f"maps/{name}", "saved_at": self.store.saved_at(path) or time.time(),
                             "cells": messages.known_cells(m), "map_id": m.map_id, "version": int(m.version),
                             "origin": list(m.origin), "why": "terrain/load"}
        self._beat_now()
        return {"name": name, "version": int(m.version), "map_id": m.map_id}

    def _on_clear(self, _req: Any, _query: zenoh.Query) -> dict:
        """Empty the map (same geometry, a new map id, so every replica resyncs) and save that at once."""
        with self.lock:
            old = self.map
            cleared = messages.known_cells(old)
            self.map = ElevationMap.empty(old.resolution, old.x_range, old.y_range, old.tile_size)
            self.restored = None
            m = self.map
        self._beat_now()
        self.save_now()
        log.info("terrain: map cleared (%d cells), new map id %s", cleared, m.map_id)
        return {"map_id": m.map_id, "version": int(m.version), "cleared_cells": cleared}

    def _name_arg(self, req: Any) -> str | None:
        err = next(iter(self._file_req.iter_errors(req)), None)
        if err is not None:
            where = "/" + "/".join(str(p) for p in err.absolute_path)
            raise ServiceError(ErrorCode.INVALID_REQUEST, err.message, where)
        name = req.get("name")
        return None if name is None else self.store.named_path(name).stem

    # ------------------------------------------------------------------ durability
    @property
    def saved_version(self) -> int:
        """The map version the durable file holds (-1: none written or read by this run)."""
        return self._saved_key[1] if self._saved_key is not None else -1

    def save_now(self) -> int:
        """Write the map to the durable file if it changed since the last save; returns the saved version."""
        with self._save_lock:
            with self.lock:
                if (self.map.map_id, int(self.map.version)) == self._saved_key and self.store.durable_path.exists():
                    self.store.confirm_durable()
                    return self.saved_version
                m = self.map.copy()
            self.store.save_durable(m)
            self._saved_key = (m.map_id, int(m.version))
            self.metrics["saved_at"] = time.time()
            return self.saved_version

    def _run_saver(self) -> None:
        """Save while the map changes; a failed save is reported and retried next period, never ends the loop."""
        while not self.svc.wait(self.save_period):
            try:
                self.save_now()
            except Exception as e:  # a full disk or a bug: say so in the status and keep trying
                self.metrics["last_error"] = f"could not save the map: {type(e).__name__}: {e}"[:300]
                log.error("terrain: %s", self.metrics["last_error"])

    def status(self) -> dict:
        """Counters and the map's identity, for operators and tests."""
        with self.lock:
            m = self.map
            st = dict(self.metrics, version=int(m.version), map_id=m.map_id, run_id=self.run_id,
                      saved_version=int(self.saved_version), maps=self.store.names(), resolution=m.resolution,
                      shape=list(m.shape), origin=list(m.origin), known_cells=messages.known_cells(m),
                      mode="fixed" if self.window is None else "rolling",
                      restored=messages.aged(self.restored), snapshot=messages.aged(self.snapshot),
                      parameter_set=self.params.name, revision=int(self.params.revision),
                      plugin_set=self.pm.loaded_set, plugins=self.pm.names())
        with self._queue_cv:
            st["queued_scans"] = len(self._queue)
        st["health"] = self.svc.health()
        return st

    # ------------------------------------------------------------------ life cycle
    def run(self) -> None:
        """Serve until SIGINT/SIGTERM; then finish the scan in hand, save the map, close."""
        self.svc.run(on_stop=self._finish)

    def shutdown(self) -> None:
        """Stop serving now (for embedding and tests): finish, save, close the session."""
        self.svc.stop()
        self._finish()
        self.svc.close()

    def _finish(self) -> None:
        """Stop the worker before the session closes, so nothing publishes on undeclared publishers."""
        self._worker.join(timeout=5.0)
        self._beat.join(timeout=2.0)
        self._saver.join(timeout=5.0)
        try:
            version = self.save_now()
            log.info("terrain: saved version %d to %s", version, self.store.durable_path)
        except OSError as e:
            log.error("terrain: could not save %s: %s", self.store.durable_path, e)
