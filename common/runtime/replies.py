"""Replies to queries: several replies or an explicit key, a reply sent later from any thread, the stand-in query
of in-process calls, and the reply key and format a query asks for."""
from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from common.model import codec
from common.model.errors import ServiceError

if TYPE_CHECKING:
    from common.runtime.service import Service

log = logging.getLogger("footstep")


@dataclass
class Reply:
    """A reply with an explicit key (for queryables on wildcard keys) or several replies to one query."""

    value: Any
    key: str | None = None


class Responder:
    """Answers one query later, from any thread (for queued work such as planning); replies exactly once."""

    def __init__(self, query: zenoh.Query, fmt: str, service: Service):
        self.query = query
        self.fmt = fmt
        self._service = service
        self._done = False
        self._lock = threading.Lock()

    @property
    def done(self) -> bool:
        return self._done

    def reply(self, obj: Any) -> None:
        with self._lock:
            if self._done:
                return
            self._done = True
            try:
                self.query.reply(str(self.query.key_expr), codec.encode(obj, self.fmt),
                                 encoding=zenoh.Encoding(codec.zenoh_encoding(self.fmt)))
            finally:
                self.query.drop()

    def error(self, err: ServiceError, extra: dict[str, Any] | None = None) -> None:
        with self._lock:
            if self._done:
                return
            self._done = True
            body = err.to_dict()
            if extra:
                body.update(extra)
            try:
                self.query.reply_err(codec.encode(body, self.fmt), encoding=zenoh.Encoding(codec.zenoh_encoding(self.fmt)))
            except Exception:
                log.warning("could not send error reply: %s", err)
            finally:
                self.query.drop()


class DirectQuery:
    """What a handler called by ``Service.call`` gets instead of a Zenoh query (and, deferred, a Responder)."""

    def __init__(self, key: str):
        self.key_expr = key
        self.parameters: dict[str, str] = {}
        self.event = threading.Event()
        self.value: Any = None
        self.failed: ServiceError | None = None
        self.fmt = codec.MSGPACK

    @property
    def done(self) -> bool:
        return self.event.is_set()

    def reply(self, obj: Any) -> None:
        if not self.event.is_set():
            self.value = obj
            self.event.set()

    def error(self, err: ServiceError, extra: dict[str, Any] | None = None) -> None:
        if not self.event.is_set():
            self.failed = err
            self.event.set()


def reply_key(q: zenoh.Query, key: str) -> str:
    return key if "*" not in key else str(q.key_expr)


def format_hint(q: zenoh.Query) -> str:
    """The reply format a query asks for, from its encoding alone (the payload is not read)."""
    try:
        enc = str(q.encoding) if q.payload is not None else ""
    except Exception:
        enc = ""
    return codec.JSON if "json" in enc.lower() else codec.MSGPACK


def format_from_selector(q: zenoh.Query) -> str:
    try:
        fmt = q.parameters.get("format")
    except Exception:
        fmt = None
    return codec.JSON if fmt == "json" else codec.MSGPACK
