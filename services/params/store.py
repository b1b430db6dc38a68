"""The parameter-set store: seed sets from ``config/params``, durable updates and active sets per role.

Updates are optimistic: the caller names the revision it changed; a stale revision is refused. Every change
is on disk (atomically) before the call returns, so an acknowledged update survives ``kill -9``.

The store is bounded, so a client cannot fill the disk one set at a time: a set is at most ``MAX_SET_BYTES``
as stored, and the stored sets are at most ``MAX_SETS`` in number and ``MAX_TOTAL_BYTES`` together. A set's
name is also its file name, so it must be a plain name (no ``/``, ``..`` or NUL, at most 64 characters).
"""
from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.config import ROLES, raw_plugin_sets
from common.pluginlib.params import ParameterSet, deep_merge
from common.runtime import guard
from common.runtime.durable import write_atomic

DEFAULT_ACTIVE = {"planner": "default", "terrain": "terrain", "step_control": "step_control"}
MAX_SET_BYTES = 1024 * 1024
MAX_SETS = 256
MAX_TOTAL_BYTES = 64 * 1024 * 1024
MAX_NAME = 64
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def check_name(name: Any, path: str = "/name") -> str:
    """A set name that is safe as a file name, or INVALID_REQUEST saying why not."""
    if not isinstance(name, str) or not name:
        raise ServiceError(ErrorCode.INVALID_REQUEST, "a set name must be a non-empty string", path)
    shown = guard.shorten(repr(name), 80)
    if len(name) > MAX_NAME:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"set name {shown} is longer than {MAX_NAME} characters", path)
    if "/" in name or "\\" in name or "\0" in name or ".." in name or not _NAME.match(name):
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"set name {shown} must be letters, digits, '_', '-' or "
                                                      "'.', without '..', '/' or NUL", path)
    return name


class ParameterStore:
    """Named parameter sets with revisions, plus the active set of each role."""

    def __init__(self, seeds: dict[str, ParameterSet], state_dir: Path, config_root: Path | None = None,
                 default_active: dict[str, str] | None = None, *, max_sets: int = MAX_SETS,
                 max_total_bytes: int = MAX_TOTAL_BYTES, max_set_bytes: int = MAX_SET_BYTES):
        self.state_dir = Path(state_dir)
        self.config_root = config_root
        self.max_sets, self.max_total_bytes, self.max_set_bytes = max_sets, max_total_bytes, max_set_bytes
        self._lock = threading.RLock()
        self._sets: dict[str, ParameterSet] = {n: s.copy() for n, s in seeds.items()}
        self._stored: dict[str, int] = {}  # name -> bytes on disk, for the quota
        for p in sorted((self.state_dir / "sets").glob("*.json")):
            s = ParameterSet.from_dict(json.loads(p.read_text(encoding="utf-8")))
            self._sets[s.name] = s
            self._stored[s.name] = p.stat().st_size
        active_file = self.state_dir / "active.json"
        wanted = dict(default_active or DEFAULT_ACTIVE)
        if active_file.exists():
            wanted.update(json.loads(active_file.read_text(encoding="utf-8")))
        self._active = {r: n for r, n in wanted.items() if r in ROLES and n in self._sets}

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self._sets)

    def get(self, name: str) -> ParameterSet:
        with self._lock:
            if name not in self._sets:
                raise ServiceError(ErrorCode.NOT_FOUND, f"no parameter set {name!r} (known: {', '.join(self.names())})")
            return self._sets[name].copy()

    def all(self) -> list[ParameterSet]:
        with self._lock:
            return [self._sets[n].copy() for n in sorted(self._sets)]

    def active(self, role: str) -> ParameterSet | None:
        with self._lock:
            n = self._active.get(role)
            return self._sets[n].copy() if n else None

    def active_roles(self) -> dict[str, str]:
        with self._lock:
            return dict(self._active)

    def check(self, ps: ParameterSet) -> None:
        """Refuse a set whose plugin set does not exist (INVALID_PARAMETERS, naming it)."""
        sets = raw_plugin_sets(self.config_root)
        name = ps.data.get("plugin_set")
        if name is not None and (not isinstance(name, str) or name not in sets):
            raise ServiceError(ErrorCode.INVALID_PARAMETERS,
                               f"plugin_set {name!r} does not exist (known: {', '.join(sorted(sets))})",
                               "/params/plugin_set")

    def update(self, name: str, params: dict[str, Any], revision: int | None, merge: bool = False) -> tuple[
            ParameterSet, list[str]]:
        """Create or change a set; returns it with its new revision and the roles whose active set changed."""
        check_name(name)
        with self._lock:
            cur = self._sets.get(name)
            cur_rev = cur.revision if cur is not None else 0
            if revision is not None and revision != cur_rev:
                raise ServiceError(ErrorCode.CONFLICT, f"stale revision {revision} for set {name!r}: it is at "
                                                       f"revision {cur_rev}; fetch it and retry", "/revision")
            data = deep_merge(cur.data, params) if (merge and cur is not None) else dict(params)
            base = data.get("inherit")
            if base:
                if base not in self._sets or base == name:
                    raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"set {name!r} inherits unknown set {base!r}",
                                       "/params/inherit")
                data = deep_merge(self._sets[base].data, data)
            new = ParameterSet(name, data, cur_rev + 1)
            self.check(new)
            blob = json.dumps(new.to_dict()).encode()
            self._check_quota(name, len(blob))
            write_atomic(self.state_dir / "sets" / f"{name}.json", blob)
            self._sets[name] = new
            self._stored[name] = len(blob)
            return new.copy(), [r for r, n in self._active.items() if n == name]

    def usage(self) -> dict[str, int]:
        """How much of the quota the stored sets use."""
        with self._lock:
            return {"sets": len(self._stored), "bytes": sum(self._stored.values()), "max_sets": self.max_sets,
                    "max_bytes": self.max_total_bytes, "max_set_bytes": self.max_set_bytes}

    def _check_quota(self, name: str, size: int) -> None:
        if size > self.max_set_bytes:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"parameter set {name!r} is {size} bytes stored; the "
                                                          f"limit is {self.max_set_bytes}", "/params")
        if name not in self._stored and len(self._stored) >= self.max_sets:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"the store already holds {len(self._stored)} sets, its "
                                                          f"quota; change an existing set instead", "/name")
        total = sum(self._stored.values()) - self._stored.get(name, 0) + size
        if total > self.max_total_bytes:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"storing {name!r} would bring the stored sets to {total} "
                                                          f"bytes, over the quota of {self.max_total_bytes}", "/params")

    def activate(self, role: str, name: str) -> ParameterSet:
        """Make ``name`` the active set of ``role`` (durably)."""
        if role not in ROLES:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"unknown role {role!r} (roles: {', '.join(ROLES)})",
                               "/role")
        with self._lock:
            ps = self.get(name)
            active = dict(self._active)
            active[role] = name
            write_atomic(self.state_dir / "active.json", json.dumps(active).encode())
            self._active = active
            return ps


def param_set_message(role: str, ps: ParameterSet) -> dict[str, Any]:
    """The message published on ``{ns}/params/active/{role}``."""
    return {"role": role, "parameter_set": ps.to_dict(), "stamp": time.time()}
