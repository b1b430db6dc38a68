"""The parameter-set store: seed sets from ``config/params``, durable updates and active sets per role.

Updates are optimistic: the caller names the revision it changed; a stale revision is refused. Every change
is on disk (atomically) before the call returns, so an acknowledged update survives ``kill -9``.
"""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

from common.pluginlib.config import ROLES, raw_plugin_sets
from common.runtime.durable import write_atomic
from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.params import ParameterSet, deep_merge

DEFAULT_ACTIVE = {"planner": "default", "terrain": "terrain", "step_control": "step_control"}


class ParameterStore:
    """Named parameter sets with revisions, plus the active set of each role."""

    def __init__(self, seeds: dict[str, ParameterSet], state_dir: Path, config_root: Path | None = None,
                 default_active: dict[str, str] | None = None):
        self.state_dir = Path(state_dir)
        self.config_root = config_root
        self._lock = threading.RLock()
        self._sets: dict[str, ParameterSet] = {n: s.copy() for n, s in seeds.items()}
        for p in sorted((self.state_dir / "sets").glob("*.json")):
            s = ParameterSet.from_dict(json.loads(p.read_text(encoding="utf-8")))
            self._sets[s.name] = s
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
            write_atomic(self.state_dir / "sets" / f"{name}.json", json.dumps(new.to_dict()).encode())
            self._sets[name] = new
            return new.copy(), [r for r, n in self._active.items() if n == name]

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
