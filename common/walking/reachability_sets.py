"""Which reachability model step control checks a plan with: the one of the parameter set the plan was made with.

A plan records its ``parameter_set`` and ``parameter_revision``. Step control follows the planner role's
param-set message (so the set the planner runs is known before any plan arrives); a plan made with another set
(a request that named one) has its set fetched from the params service, and without a params service the
shipped set of that name is used. A plan that names no set is checked with the planner's active set.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import StepPlan
from common.pluginlib.params import ParameterSet
from common.walking.reachability import ReachabilityModel

log = logging.getLogger("footstep.step_control")

#: Most sets whose models are kept (one per set name).
MAX_SETS = 32


class ReachabilitySets:
    """Reachability models by parameter set name, newest revision seen first."""

    def __init__(self, fetch: Callable[[str], ParameterSet | None] | None = None,
                 shipped: Callable[[], dict[str, ParameterSet]] | None = None):
        self._fetch = fetch
        self._shipped = shipped
        self._lock = threading.Lock()
        self._models: dict[str, ReachabilityModel] = {}
        self.active: str = ""

    def follow(self, ps: ParameterSet) -> None:
        """The planner role's set changed (a param-set message): plans without a set name are checked with it."""
        model = ReachabilityModel.from_params(ps)
        with self._lock:
            self._store(model)
            self.active = ps.name

    def _store(self, model: ReachabilityModel) -> None:
        if model.set_name not in self._models and len(self._models) >= MAX_SETS:
            self._models.pop(next(iter(self._models)))
        self._models[model.set_name] = model

    def _load(self, name: str) -> ParameterSet | None:
        if self._fetch is not None:
            try:
                ps = self._fetch(name)
                if ps is not None:
                    return ps
            except ServiceError as e:
                if e.code == ErrorCode.NOT_FOUND:
                    return None
                log.warning("step_control: could not fetch parameter set %s from params (%s); using the shipped one",
                            name, e.message)
        if self._shipped is not None:
            return self._shipped().get(name)
        return None

    def model_for(self, plan: StepPlan) -> ReachabilityModel:
        """The model of the set ``plan`` was made with; ServiceError (INVALID_PARAMETERS) for an unknown set."""
        with self._lock:
            name = plan.parameter_set or self.active or "default"
            have = self._models.get(name)
        if have is not None and (not plan.parameter_set or int(plan.parameter_revision) <= have.revision):
            return have
        ps = self._load(name)
        if ps is None:
            if have is not None:
                return have
            raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"the plan was made with parameter set {name!r}, which "
                               "neither the params service nor the shipped sets know, so step control cannot check "
                               "its reachability", "plan/parameter_set")
        try:
            model = ReachabilityModel.from_params(ps)
        except (ValueError, TypeError) as e:
            raise ServiceError(ErrorCode.INVALID_PARAMETERS, f"parameter set {name!r} has no usable reachability "
                               f"model: {e}", "plan/parameter_set") from None
        with self._lock:
            self._store(model)
        return model


def params_fetcher(get: Callable[..., Any]) -> Callable[[str], ParameterSet | None]:
    """A fetch for ReachabilitySets that asks ``{ns}/params/sets/{name}`` through ``get(suffix, timeout=...)``."""
    def fetch(name: str) -> ParameterSet | None:
        reply = get(f"params/sets/{name}", timeout=2.0)
        d = reply.get("parameter_set", reply) if isinstance(reply, dict) else None
        return ParameterSet.from_dict(d) if isinstance(d, dict) else None
    return fetch
