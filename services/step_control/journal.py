"""An append-only, fsynced journal of walks so a restarted step controller knows what was executed.

One JSON object per line: ``walk`` (the plan and start feet; starting a walk compacts the file to this one
record, atomically), ``update`` (the queue after a stitch), ``sent``, ``performed`` (with the feet after the
step and its ``landing``: the planned and the actual pose and the error between them) and ``end``. A torn last
line (a crash mid-write) is ignored on recovery. The file stays bounded: past ``max_records`` lines it is
compacted (atomically) to one ``walk`` record holding what is left to do.
"""
from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Recovery:
    """What the journal says about the last walk."""

    walk_id: int
    plan: dict[str, Any]
    steps: list[dict[str, Any]]
    last_performed: int
    last_sent: int
    feet: dict[str, Any] | None
    ended: bool
    end_state: str = ""
    performed: list[int] = field(default_factory=list)

    def remaining(self) -> list[dict[str, Any]]:
        """The journaled steps not yet performed."""
        return [s for s in self.steps if int(s["index"]) > self.last_performed]


class Journal:
    """The journal file at ``path`` (its directory is created)."""

    def __init__(self, path: str | os.PathLike, max_records: int = 20000):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.max_records = int(max_records)
        self._lock = threading.Lock()
        self._fh: Any = None
        self._records = sum(1 for _ in open(self.path, "rb")) if self.path.exists() else 0

    def _append(self, rec: dict[str, Any]) -> None:
        rec["t"] = time.time()
        line = json.dumps(rec, separators=(",", ":")) + "\n"
        with self._lock:
            if self._fh is None:
                self._fh = open(self.path, "a", encoding="utf-8")
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._records += 1
            if self._records <= self.max_records:
                return
        self.compact()

    def _rewrite(self, records: list[dict[str, Any]]) -> None:
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None
            with open(tmp, "w", encoding="utf-8") as f:
                for rec in records:
                    f.write(json.dumps(rec, separators=(",", ":")) + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
            self._records = len(records)

    def start_walk(self, walk_id: int, plan: dict[str, Any], feet: dict[str, Any] | None) -> None:
        """Begin a walk: the file is atomically replaced by this walk's first record."""
        self._rewrite([{"event": "walk", "walk_id": walk_id, "plan": plan, "feet": feet, "t": time.time()}])

    def compact(self) -> None:
        """Replace the file by one record of the last walk's remaining steps and progress."""
        rec = self.recover()
        if rec is None:
            return
        plan = dict(rec.plan, steps=rec.remaining())
        out: list[dict[str, Any]] = [{"event": "walk", "walk_id": rec.walk_id, "plan": plan, "feet": rec.feet,
                                      "last_performed": rec.last_performed, "t": time.time()}]
        if rec.ended:
            out.append({"event": "end", "walk_id": rec.walk_id, "state": rec.end_state, "t": time.time()})
        self._rewrite(out)

    def update(self, walk_id: int, steps: list[dict[str, Any]]) -> None:
        self._append({"event": "update", "walk_id": walk_id, "steps": steps})

    def sent(self, walk_id: int, index: int) -> None:
        self._append({"event": "sent", "walk_id": walk_id, "index": index})

    def performed(self, walk_id: int, index: int, feet: dict[str, Any] | None,
                  landing: dict[str, Any] | None = None) -> None:
        """Step ``index`` was performed; ``feet`` are the robot's feet after it, ``landing`` its planned and actual
        pose and the error between them."""
        rec: dict[str, Any] = {"event": "performed", "walk_id": walk_id, "index": index, "feet": feet}
        if landing is not None:
            rec["landing"] = landing
        self._append(rec)

    def end(self, walk_id: int, state: str, message: str = "") -> None:
        self._append({"event": "end", "walk_id": walk_id, "state": state, "message": message})

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def recover(self) -> Recovery | None:
        """The last walk as journaled, or None if there is no journal."""
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            return None
        rec: Recovery | None = None
        for line in lines:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            ev = r.get("event")
            if ev == "walk":
                steps = list(r["plan"].get("steps", []))
                done = int(r.get("last_performed", int(steps[0]["index"]) - 1 if steps else -1))
                rec = Recovery(int(r["walk_id"]), r["plan"], steps, done, done, r.get("feet"), False)
            elif rec is None or int(r.get("walk_id", -1)) != rec.walk_id:
                continue
            elif ev == "update":
                rec.steps = list(r["steps"])
            elif ev == "sent":
                rec.last_sent = max(rec.last_sent, int(r["index"]))
            elif ev == "performed":
                rec.last_performed = max(rec.last_performed, int(r["index"]))
                rec.performed.append(int(r["index"]))
                rec.feet = r.get("feet") or rec.feet
            elif ev == "end":
                rec.ended, rec.end_state = True, str(r.get("state", ""))
        return rec
