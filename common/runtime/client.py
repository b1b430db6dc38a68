"""A small client for the services, for the CLI, the demo and scripts (any Zenoh client can do the same)."""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.messages import StepPlanRequest


def request_once(session: zenoh.Session, key: str, request: Any = None, *, timeout: float = 5.0,
                 fmt: str = codec.MSGPACK) -> Any:
    """One request/reply; ServiceError(TIMEOUT) when nobody answers, the remote error when it fails."""
    kwargs: dict[str, Any] = {"timeout": timeout}
    if request is not None:
        kwargs["payload"] = codec.encode(request, fmt)
        kwargs["encoding"] = zenoh.Encoding(codec.zenoh_encoding(fmt))
    for r in session.get(key, **kwargs):
        if r.ok is not None:
            obj, _ = codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))
            return obj
        body = r.err.payload.to_bytes()
        if body == b"Timeout":
            raise ServiceError(ErrorCode.TIMEOUT, f"no reply from {key} within {timeout} s")
        try:
            obj, _ = codec.decode(body, str(r.err.encoding))
            raise ServiceError.from_dict(obj)
        except codec.DecodeError:
            raise ServiceError(ErrorCode.INTERNAL, body.decode(errors="replace")) from None
    raise ServiceError(ErrorCode.TIMEOUT, f"nobody answers {key} (is the service up?)")


class FootstepClient:
    """Requests to the services of one namespace over an open session."""

    def __init__(self, session: zenoh.Session, namespace: str = "footstep"):
        self.session = session
        self.ns = namespace.strip("/")

    def key(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}"

    def request(self, suffix: str, req: Any = None, timeout: float = 10.0) -> Any:
        return request_once(self.session, self.key(suffix), req, timeout=timeout)

    def plan(self, request: StepPlanRequest | dict[str, Any], timeout: float | None = None,
             on_feedback: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
        """Ask for a plan; ``on_feedback`` sees the planner's feedback for this request while it runs."""
        req = request.to_dict() if isinstance(request, StepPlanRequest) else dict(request)
        sub = None
        if on_feedback is not None:
            rid = req.get("id")

            def fb(s: zenoh.Sample) -> None:
                try:
                    obj, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
                except codec.DecodeError:
                    return
                if rid is None or obj.get("id") == rid:
                    on_feedback(obj)

            sub = self.session.declare_subscriber(self.key("planner/feedback"), fb)
        try:
            t = timeout if timeout is not None else float(req.get("max_planning_time", 2.0)) + 10.0
            return self.request("planner/plan", req, timeout=t)
        finally:
            if sub is not None:
                sub.undeclare()

    def alive(self, timeout: float = 1.0) -> list[str]:
        """Names of the services whose liveliness token is up."""
        out = []
        for r in self.session.liveliness().get(self.key("alive/*"), timeout=timeout):
            if r.ok is not None:
                out.append(str(r.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(out)

    def wait_for(self, services: list[str], timeout: float = 30.0, stop: threading.Event | None = None) -> list[str]:
        """Wait until all ``services`` are alive; returns the ones still missing at the deadline."""
        import time
        deadline = time.monotonic() + timeout
        missing = list(services)
        while time.monotonic() < deadline and not (stop and stop.is_set()):
            up = self.alive(0.5)
            missing = [s for s in services if s not in up]
            if not missing:
                return []
            time.sleep(0.2)
        return missing
