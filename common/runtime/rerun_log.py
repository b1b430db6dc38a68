"""One place that opens the Rerun sink for a service: off, save FILE, connect URL or spawn.

All services use application id ``footstep_planning`` and share a recording id (``FOOTSTEP_RECORDING_ID``,
default derived from the namespace), so one viewer shows one world. With ``off`` nothing is buffered;
a stream is never left without a sink (rerun would buffer without bound).

Timelines, the same in every service: ``time`` (wall clock, set by ``stamp`` before each log) and the
sequences ``plan`` (planner requests) and ``step`` (step indices). Rerun's own ``log_time`` is turned off so
there is one wall clock only.
"""
from __future__ import annotations

import os
import shlex
import time
import uuid
from typing import Any

APP_ID = "footstep_planning"
TIME = "time"
PLAN = "plan"
STEP = "step"
FLUSH_TICK = 1.0


def stamp(rec: Any, *, plan: int | None = None, step: int | None = None) -> None:
    """Set the shared timelines for the next logs of this thread (rerun keeps times per thread)."""
    rec.set_time(TIME, timestamp=time.time())
    if plan is not None:
        rec.set_time(PLAN, sequence=int(plan))
    if step is not None:
        rec.set_time(STEP, sequence=int(step))


def recording_id(namespace: str = "footstep") -> str:
    """The shared recording id: ``$FOOTSTEP_RECORDING_ID`` or a stable id of the namespace."""
    return os.environ.get("FOOTSTEP_RECORDING_ID") or str(uuid.uuid5(uuid.NAMESPACE_URL, f"footstep/{namespace}"))


def parse_sink(spec: str | None) -> tuple[str, str | None]:
    """('off'|'save'|'connect'|'spawn', argument) from a ``--rerun`` value; ValueError on anything else."""
    if not spec:
        return "off", None
    parts = shlex.split(spec) if " " in spec.strip() else spec.split("=", 1) if "=" in spec else [spec]
    kind = parts[0].lower()
    arg = parts[1] if len(parts) > 1 else None
    if kind == "off":
        return "off", None
    if kind == "spawn":
        return "spawn", None
    if kind in ("save", "connect") and arg:
        return kind, arg
    if kind == "connect":
        return "connect", "rerun+http://127.0.0.1:9876/proxy"
    raise ValueError(f"--rerun must be 'off', 'save FILE', 'connect URL' or 'spawn', got {spec!r}")


def open_recording(spec: str | None, service: str, namespace: str = "footstep") -> Any | None:
    """A RecordingStream for ``service`` writing to the chosen sink, or None when logging is off.

    With ``save FILE`` several services of one ``footstep up`` write ``FILE`` with the service name inserted
    before the extension (one file per process; rerun opens them together as one recording).
    """
    kind, arg = parse_sink(spec)
    if kind == "off":
        return None
    import rerun as rr

    rec = rr.RecordingStream(APP_ID, recording_id=recording_id(namespace), batcher_config=_batcher(rr))
    if kind == "save":
        path = arg if os.environ.get("FOOTSTEP_RERUN_SPLIT") != "1" else _split_path(arg, service)
        rec.save(path)
    elif kind == "connect":
        rec.connect_grpc(arg)
    else:
        rec.spawn()
    rec.set_log_time_enabled(False)
    stamp(rec)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("log", rr.TextLog(f"{service} started", level=rr.TextLogLevel.INFO))
    return rec


def _batcher(rr: Any) -> Any:
    """Chunks gathered for ``FLUSH_TICK`` s (unless ``RERUN_FLUSH_TICK_SECS`` says otherwise): every chunk carries
    its own schema (1-4 kB), so small logs flushed every 0.2 s (rerun's default) made most of a recording."""
    if os.environ.get("RERUN_FLUSH_TICK_SECS"):
        return None
    return rr.ChunkBatcherConfig(flush_tick=FLUSH_TICK)


def _split_path(path: str, service: str) -> str:
    root, ext = os.path.splitext(path)
    return f"{root}.{service}{ext or '.rrd'}"


def close_recording(rec: Any | None) -> None:
    """Flush and close a stream (no-op for None)."""
    if rec is None:
        return
    try:
        rec.flush()
        rec.disconnect()
    except Exception:
        pass


def blueprint() -> Any:
    """The live view: the 3D world (terrain, plan by risk, feet, expansions), time series and the text log."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="world", origin="/world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="planner", origin="/metrics/planner"),
                rrb.TimeSeriesView(name="terrain", origin="/metrics/terrain"),
                rrb.TimeSeriesView(name="step control", origin="/metrics/step_control"),
                rrb.TextLogView(name="log", origin="/log"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def send_blueprint(url: str, namespace: str = "footstep") -> None:
    """Send the default blueprint to a viewer or proxy at ``url`` for the shared recording."""
    import rerun as rr

    rec = rr.RecordingStream(APP_ID, recording_id=recording_id(namespace))
    rec.connect_grpc(url, default_blueprint=blueprint())
    rec.set_log_time_enabled(False)
    stamp(rec)
    rec.log("log", rr.TextLog("footstep planning: live view", level=rr.TextLogLevel.INFO))
    rec.flush()
    rec.disconnect()
