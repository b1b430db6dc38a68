"""The params service's Zenoh shell around ParameterStore."""
from __future__ import annotations

import argparse
import logging
import threading
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.config import ROLES, config_dir, parameter_sets
from common.pluginlib.param_schema import validate_params
from common.runtime.replies import Reply
from common.runtime.service import Service
from common.runtime.state import service_dir
from services.params.store import ParameterStore, param_set_message

log = logging.getLogger("footstep.params")


class ParamsService:
    """Serves ``{ns}/params/...`` and publishes the active set of each role when it changes."""

    def __init__(self, args: argparse.Namespace):
        root = config_dir()
        self.config_root = root
        where = service_dir("params", args.namespace, getattr(args, "state_dir", None))
        self.store = ParameterStore(parameter_sets(root), where, root)
        self.svc = Service("params", args)
        self.svc.queryable("params/sets/*", self.on_get)
        self.svc.queryable("params/update", self.on_update, schema="params_update")
        self.svc.queryable("params/activate", self.on_activate, schema="params_activate")
        self.svc.queryable("params/active/*", self.on_active)
        for role in self.store.active_roles():
            self.publish_active(role)
        # services that came up first may not be matched yet: say it once more when the routes have settled
        threading.Timer(1.0, self._republish).start()

    def _republish(self) -> None:
        if not self.svc.stopping:
            for role in self.store.active_roles():
                self.publish_active(role)

    def on_get(self, _req: Any, q: Any) -> Any:
        name = str(q.key_expr).rsplit("/", 1)[-1]
        if name == "*":
            return [Reply(ps.to_dict(), self.svc.key(f"params/sets/{ps.name}")) for ps in self.store.all()]
        return self.store.get(name).to_dict()

    def on_update(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        validate_params(req["params"], self.config_root)
        ps, roles = self.store.update(req["name"], req["params"], req.get("revision"), bool(req.get("merge", False)))
        for role in roles:
            self.publish_active(role)
        self._log(f"parameter set {ps.name} is at revision {ps.revision}")
        return {"parameter_set": ps.to_dict(), "active_for": roles}

    def on_activate(self, req: dict[str, Any], _q: Any) -> dict[str, Any]:
        ps = self.store.activate(req["role"], req["name"])
        msg = self.publish_active(req["role"])
        self._log(f"{req['role']} now uses parameter set {ps.name} (revision {ps.revision})")
        return msg

    def on_active(self, _req: Any, q: Any) -> dict[str, Any]:
        role = str(q.key_expr).rsplit("/", 1)[-1]
        if role not in ROLES:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"unknown role {role!r} (roles: {', '.join(ROLES)})")
        ps = self.store.active(role)
        if ps is None:
            raise ServiceError(ErrorCode.NOT_FOUND, f"no active parameter set for role {role!r}")
        return param_set_message(role, ps)

    def publish_active(self, role: str) -> dict[str, Any]:
        ps = self.store.active(role)
        msg = param_set_message(role, ps) if ps else {}
        if ps is not None:
            self.svc.publish(f"params/active/{role}", msg)
        return msg

    def _log(self, text: str) -> None:
        log.info(text)
        if self.svc.rr is not None:
            import rerun as rr

            from common.runtime.rerun_log import stamp
            stamp(self.svc.rr)
            self.svc.rr.log("log/params", rr.TextLog(text))

    def run(self) -> None:
        self.svc.run()
