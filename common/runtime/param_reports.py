"""The parameter-set half of a service: follow a role's active set and say on ``{ns}/params/applied/{service}``
whether each one was loaded, so an operator learns which set every service runs."""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.params import ParameterSet

log = logging.getLogger("footstep")


class ParamSetReports:
    """Mixed into ``Service``, whose session, queryables and publishers it uses, and whose ``__init__`` sets its state."""

    def on_param_set(self, role: str, callback: Callable[[ParameterSet], None], *, report: bool = True) -> None:
        """Follow the active parameter set of ``role``: now (by query, for late joiners) and on every change.

        ``callback`` loads the set (now or later) and says how it went with ``report_applied``; a set that
        cannot be read is reported refused here. ``report=False`` for a role a service only looks at (it
        does not run that role's set, so it reports nothing about it).
        """
        def apply(obj: Any) -> None:
            try:
                ps = ParameterSet.from_dict(obj.get("parameter_set", obj))
            except (KeyError, TypeError, ValueError, AttributeError) as e:
                log.warning("%s: ignored a malformed param-set message", self.name)
                if not report:
                    return
                name = obj.get("parameter_set", {}).get("name", "?") if isinstance(obj, dict) and \
                    isinstance(obj.get("parameter_set"), dict) else "?"
                self.report_applied(role, ParameterSet(str(name)), False, f"malformed param-set message: {e}")
                return
            callback(ps)

        self.subscribe(f"params/active/{role}", apply)
        if report and self._applied_qbl is None:
            self._applied_qbl = self.queryable(f"params/applied/{self.name}", self._on_applied_query)

        def fetch() -> None:
            try:
                for r in self.session.get(self.key(f"params/active/{role}"), timeout=2.0):
                    if r.ok is not None:
                        obj, _ = codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))
                        apply(obj)
                        break
            except Exception:
                log.info("%s: no active %s parameter set yet", self.name, role)

        threading.Thread(target=fetch, name=f"{self.name}-params", daemon=True).start()

    def report_applied(self, role: str, ps: ParameterSet, applied: bool, error: str | None = None,
                       pending: bool = False) -> dict[str, Any]:
        """Say on ``{ns}/params/applied/{service}`` whether the set of a param-set message was loaded, and why not.

        ``running`` in the report is the set the service runs afterwards (the new one, or the one it kept).
        ``pending`` says the service holds the set and loads it once it is free (step_control, after a walk); a
        report with ``applied`` true or false follows then.
        """
        with self._applied_lock:
            if applied:
                self._running[role] = {"name": ps.name, "revision": int(ps.revision)}
            report = {"role": role, "service": self.name, "name": ps.name, "revision": int(ps.revision),
                      "applied": bool(applied),
                      "error": None if applied or pending else str(error or "refused")[:500],
                      "time": time.time(), "running": self._running.get(role)}
            if pending:
                report["pending"] = True
            self._applied[role] = report
        if pending:
            log.info("%s: parameter set %s (revision %d) for role %s is pending: %s", self.name, ps.name, ps.revision,
                     role, error or "it is applied once the service is free")
        elif applied:
            log.info("%s: applied parameter set %s (revision %d) for role %s", self.name, ps.name, ps.revision, role)
        else:
            log.warning("%s: refused parameter set %s (revision %d) for role %s: %s", self.name, ps.name,
                        ps.revision, role, report["error"])
        try:
            if not self._closed:
                self.publish(f"params/applied/{self.name}", report)
        except Exception as e:
            log.warning("%s: could not publish the applied report: %s", self.name, e)
        return report

    def running_set(self, role: str, ps: ParameterSet) -> None:
        """Record the set a service starts with (before any param-set message), for ``params list``."""
        with self._applied_lock:
            self._running[role] = {"name": ps.name, "revision": int(ps.revision)}

    def _on_applied_query(self, _req: Any, _q: Any) -> Any:
        with self._applied_lock:
            reports = list(self._applied.values())
            running = dict(self._running)
        if not reports:
            if not running:
                raise ServiceError(ErrorCode.NOT_FOUND, f"{self.name} has received no parameter set yet")
            role, cur = next(iter(running.items()))
            return {"role": role, "service": self.name, "name": cur["name"], "revision": cur["revision"],
                    "applied": True, "error": None, "time": time.time(), "running": cur, "initial": True}
        return max(reports, key=lambda r: r["time"])
