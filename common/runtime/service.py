"""The service base: a Zenoh session with validated queryables, publishers, a liveliness token and clean shutdown.

A handler receives the decoded, schema-validated request and returns the reply object; any exception it
raises becomes an error reply (``{"error": {code, message, path}}`` via ``reply_err``) and the service
goes on answering. Replies use the request's format (msgpack or JSON).
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import zenoh

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.schemas import validate
from common.pluginlib.params import ParameterError
from common.runtime import guard, keyspace
from common.runtime.client import request_once
from common.runtime.param_reports import ParamSetReports
from common.runtime.replies import DirectQuery, Reply, Responder, format_from_selector, format_hint, reply_key
from common.runtime.rerun_log import close_recording, open_recording
from common.runtime.supervise import EXIT_WORKER_DIED, Faults, Supervisor
from common.runtime.zenoh_session import SessionOptions, open_session, options_from_args

log = logging.getLogger("footstep")

#: Requests of ``concurrent`` queryables running or waiting for the worker pool; more are answered BUSY at once.
MAX_IN_FLIGHT = 64
#: The payload limit of a key that is not in the key space (a plugin's own keys).
DEFAULT_MAX_PAYLOAD = 1024 * 1024


Handler = Callable[[Any, zenoh.Query], Any]


class Service(ParamSetReports):
    """A thin shell around a library: owns the session, declares entities, answers until stopped."""

    def __init__(self, name: str, opts: SessionOptions | argparse.Namespace, *, session: zenoh.Session | None = None):
        self.name = name
        self.opts = options_from_args(opts) if isinstance(opts, argparse.Namespace) else opts
        self.ns = self.opts.namespace.strip("/")
        self.session = session or open_session(self.opts)
        self._owns_session = session is None
        self.rr = open_recording(self.opts.rerun, name, self.ns)
        self._stop = threading.Event()
        self._entities: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._pool = ThreadPoolExecutor(max_workers=8, thread_name_prefix=f"{name}-q")
        self._closed = False
        self._token: Any = None
        self.dropped_samples = 0
        self._token_lock = threading.Lock()
        self.faults = Faults(name)
        self._applied_lock = threading.Lock()
        self._applied: dict[str, dict[str, Any]] = {}
        self._running: dict[str, dict[str, Any]] = {}
        self._applied_qbl: Any = None
        self._handlers: dict[str, _Endpoint] = {}
        self._in_flight = threading.BoundedSemaphore(MAX_IN_FLIGHT)
        self.supervisor = Supervisor(name, lambda: self._stop.is_set(), self._fail)

    def key(self, suffix: str) -> str:
        """The full key of ``suffix`` in this service's namespace."""
        return f"{self.ns}/{suffix}" if self.ns else suffix

    def queryable(self, suffix: str, handler: Handler, schema: str | None = None, *,
                  max_payload: int | None = None, concurrent: bool = False, deferred: bool = False) -> Any:
        """Declare ``{ns}/{suffix}``; requests pass the decode guard with the key's limit from the key space.

        ``concurrent`` runs handlers on a worker pool so a slow one blocks nothing; with ``deferred`` the handler
        gets a ``Responder`` instead of the query and answers through it whenever it is ready.
        """
        key = self.key(suffix)
        if max_payload is None:
            max_payload = keyspace.max_bytes(suffix, DEFAULT_MAX_PAYLOAD)

        def answer(q: zenoh.Query) -> None:
            self._answer(q, key, handler, schema, max_payload, deferred)

        def answer_then_release(q: zenoh.Query) -> None:
            try:
                answer(q)
            finally:
                self._in_flight.release()

        def on_query(q: zenoh.Query) -> None:
            if concurrent:
                if not self._in_flight.acquire(blocking=False):
                    self._reply_error(q, ServiceError(ErrorCode.BUSY, f"{MAX_IN_FLIGHT} requests are in progress; "
                                                                      f"retry later"), format_hint(q))
                    q.drop()
                    return
                try:
                    self._pool.submit(answer_then_release, q)
                except RuntimeError:
                    self._in_flight.release()
                    self._reply_error(q, ServiceError(ErrorCode.BUSY, "service is shutting down"), codec.MSGPACK)
            else:
                answer(q)

        qbl = self.session.declare_queryable(key, on_query)
        self._entities.append(qbl)
        self._handlers[suffix] = _Endpoint(handler, schema, max_payload, deferred)
        return qbl

    def _answer(self, q: zenoh.Query, key: str, handler: Handler, schema: str | None, max_payload: int,
                deferred: bool = False) -> None:
        fmt = codec.MSGPACK
        handed_over = False
        try:
            payload = q.payload
            enc = str(q.encoding) if payload is not None else None
            size = guard.payload_size(payload)
            if size:
                # before the copy only the encoding can say; a client that did not say reads JSON best
                fmt = codec.MSGPACK if enc and "msgpack" in enc.lower() else codec.JSON
                guard.check_size(size, max_payload, key)
                data = payload.to_bytes()
                fmt = codec.sniff_format(data, enc)
                request, fmt = guard.decode_payload(data, enc, limit=max_payload, key=key)
            else:
                fmt = format_from_selector(q)
                request = {}
            if schema is not None:
                validate(schema, request)
            if deferred:
                handler(request, Responder(q, fmt, self))
                handed_over = True
                return
            result = handler(request, q)
            replies = result if isinstance(result, list) and result and isinstance(result[0], Reply) else [result]
            for r in replies:
                if isinstance(r, Reply):
                    q.reply(r.key or str(q.key_expr), codec.encode(r.value, fmt),
                            encoding=zenoh.Encoding(codec.zenoh_encoding(fmt)))
                else:
                    q.reply(reply_key(q, key), codec.encode(r, fmt), encoding=zenoh.Encoding(codec.zenoh_encoding(fmt)))
        except Exception as e:  # a bug must not take the service down; the client learns what happened
            self._reply_error(q, self.error_for(e, key), fmt)
        finally:
            if not handed_over:
                q.drop()

    def error_for(self, e: Exception, key: str) -> ServiceError:
        """The error reply for an exception of a handler: client mistakes by type, anything else INTERNAL (counted
        and logged with its traceback, as it is a bug of ours)."""
        if isinstance(e, ServiceError):
            return e
        if isinstance(e, codec.DecodeError):
            return ServiceError(ErrorCode.INVALID_REQUEST, guard.shorten(str(e)))
        if isinstance(e, ParameterError):
            return ServiceError(ErrorCode.INVALID_PARAMETERS, guard.shorten(str(e)))
        if isinstance(e, (ValueError, KeyError, TypeError)):
            msg = f"missing field {e}" if isinstance(e, KeyError) else str(e)
            return ServiceError(ErrorCode.INVALID_REQUEST, guard.shorten(msg))
        self.faults.record(key, e)
        return ServiceError(ErrorCode.INTERNAL, guard.shorten(f"{type(e).__name__}: {e}"))

    def call(self, suffix: str, request: Any = None, *, payload: bytes | None = None, encoding: str | None = None,
             key: str | None = None, timeout: float = 30.0) -> Any:
        """Run the handler of queryable ``suffix`` in-process, exactly as a query would (guard, schema, handler,
        error mapping), without Zenoh: for tests, fuzzing and embedding. Returns the reply object; raises the
        ServiceError the client would get. ``payload`` (raw bytes) goes through the decode guard; ``request`` (an
        object) through the structure checks."""
        ep = self._handlers[suffix]
        full = self.key(key or suffix)
        try:
            if payload is not None:
                request, fmt = guard.decode_payload(payload, encoding, limit=ep.max_payload, key=full) \
                    if payload else ({}, codec.MSGPACK)
            else:
                request = {} if request is None else request
                guard.check_structure(request)
            if ep.schema is not None:
                validate(ep.schema, request)
            q = DirectQuery(full)
            if ep.deferred:
                ep.handler(request, q)
                if not q.event.wait(timeout):
                    raise ServiceError(ErrorCode.TIMEOUT, f"no reply from {full} within {timeout} s")
                if q.failed is not None:
                    raise q.failed
                return q.value
            return ep.handler(request, q)
        except ServiceError:
            raise
        except Exception as e:
            raise self.error_for(e, full) from e

    def _reply_error(self, q: zenoh.Query, err: ServiceError, fmt: str) -> None:
        try:
            q.reply_err(codec.encode(err.to_dict(), fmt), encoding=zenoh.Encoding(codec.zenoh_encoding(fmt)))
        except Exception:
            log.warning("%s: could not send error reply: %s", self.name, err)

    def publisher(self, suffix: str, **kwargs: Any) -> Any:
        """A (cached) publisher on ``{ns}/{suffix}``."""
        if suffix not in self._publishers:
            pub = self.session.declare_publisher(self.key(suffix), **kwargs)
            self._publishers[suffix] = pub
            self._entities.append(pub)
        return self._publishers[suffix]

    def publish(self, suffix: str, obj: Any, fmt: str = codec.MSGPACK, *, json_twin: bool = False) -> None:
        """Encode and publish ``obj`` on ``{ns}/{suffix}``.

        ``json_twin`` also publishes it as JSON on ``{ns}/{suffix}/json`` while anyone subscribes there, so a
        JSON-only client (zenoh-cli, a browser bridge) can follow feedback without a msgpack decoder.
        """
        self.publisher(suffix).put(codec.encode(obj, fmt), encoding=zenoh.Encoding(codec.zenoh_encoding(fmt)))
        if json_twin:
            twin = self.publisher(f"{suffix}/json")
            if twin.matching_status.matching:
                twin.put(codec.encode(obj, codec.JSON), encoding=zenoh.Encoding(codec.zenoh_encoding(codec.JSON)))

    def subscribe(self, suffix: str, callback: Callable[[Any], None], *, raw: bool = False,
                  handler: Any = None, max_payload: int | None = None) -> Any:
        """Subscribe to ``{ns}/{suffix}``; ``callback`` gets the guarded, decoded object (or the Sample when ``raw``).

        A sample that fails the guard or the callback is counted in ``dropped_samples``, logged and dropped; it
        never reaches Zenoh's thread and never ends the subscription.
        """
        limit = max_payload if max_payload is not None else keyspace.max_bytes(suffix, DEFAULT_MAX_PAYLOAD)

        def on_sample(s: zenoh.Sample) -> None:
            try:
                if raw:
                    callback(s)
                else:
                    obj, _ = guard.decode_payload(s.payload, str(s.encoding), limit=limit, key=str(s.key_expr))
                    callback(obj)
            except ServiceError as e:
                self.dropped_samples += 1
                log.warning("%s: dropped a sample on %s: %s", self.name, s.key_expr, e)
            except Exception as e:
                self.dropped_samples += 1
                self.faults.record(str(s.key_expr), e)

        if handler is not None:
            sub = self.session.declare_subscriber(self.key(suffix), handler)
        else:
            sub = self.session.declare_subscriber(self.key(suffix), on_sample)
        self._entities.append(sub)
        return sub

    def get(self, suffix: str, request: Any = None, timeout: float = 5.0, fmt: str = codec.MSGPACK) -> Any:
        """Query ``{ns}/{suffix}`` and return the first reply's object; raises ServiceError on an error reply."""
        return request_once(self.session, self.key(suffix), request, timeout=timeout, fmt=fmt)

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def announce(self) -> None:
        """Declare the liveliness token ``{ns}/alive/{name}``: the service is ready (``run`` does it too)."""
        with self._token_lock:
            if self._token is None and not self._closed and self.supervisor.failure is None:
                self._token = self.session.liveliness().declare_token(self.key(f"alive/{self.name}"))

    def _withdraw(self) -> None:
        """Undeclare the liveliness token: nobody may think the service works once it does not."""
        with self._token_lock:
            token, self._token = self._token, None
        if token is not None:
            try:
                token.undeclare()
            except Exception:
                pass

    def worker(self, name: str, target: Callable[[], None], *, restart: bool = False) -> threading.Thread:
        """Run ``target`` (a loop until ``stopping``) supervised: if it dies, it is restarted in place
        (``restart``, within a budget) or the service withdraws its token, stops and exits non-zero."""
        return self.supervisor.start(name, target, restart=restart)

    def busy(self, name: str, limit: float, what: str) -> contextlib.AbstractContextManager[None]:
        """Mark one unit of worker ``name``'s work; past ``limit`` seconds the worker counts as hung and the
        service fails as if it had died (so a launcher restarts it)."""
        return self.supervisor.busy(name, limit, what)

    def _fail(self, reason: str) -> None:
        self._withdraw()
        self._stop.set()

    @property
    def failure(self) -> str | None:
        """Why the service failed (a supervised worker died), or None."""
        return self.supervisor.failure

    def health(self) -> dict[str, Any]:
        """Workers and message faults, for status replies."""
        return {"workers": self.supervisor.snapshot(), "faults": self.faults.snapshot(), "failure": self.failure}

    def run(self, on_stop: Callable[[], None] | None = None) -> None:
        """Announce readiness, block until SIGINT/SIGTERM (or ``stop()``), then close cleanly.

        ``on_stop`` runs after the stop and before the session closes: the place to finish work that still
        publishes, or to save state. When a supervised worker died it raises SystemExit(EXIT_WORKER_DIED).
        """
        self._serve_info()
        self.announce()
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self._stop.set())
        try:
            while not self._stop.wait(0.2):
                pass
        finally:
            self._stop.set()
            try:
                if on_stop is not None:
                    on_stop()
            finally:
                self.close()
        if self.failure is not None:
            raise SystemExit(EXIT_WORKER_DIED)

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``; True if the service is stopping."""
        return self._stop.wait(seconds)

    def _serve_info(self) -> None:
        """Answer ``{ns}/info/{name}``: who this service is (version, process, uptime), for ``footstep status``."""
        import os
        import socket

        from common.version import version
        started = time.time()

        def info(_req: Any, _q: Any) -> dict[str, Any]:
            return {"service": self.name, "version": version(), "namespace": self.ns, "pid": os.getpid(),
                    "host": socket.gethostname(), "started": started, "uptime": time.time() - started}

        self.queryable(f"info/{self.name}", info)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._withdraw()
        self._pool.shutdown(wait=False, cancel_futures=True)
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:
                pass
        close_recording(self.rr)
        if self._owns_session:
            try:
                self.session.close()
            except Exception:
                pass


@dataclass
class _Endpoint:
    handler: Handler
    schema: str | None
    max_payload: int
    deferred: bool
