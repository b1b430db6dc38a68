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
from common.pluginlib.params import ParameterError, ParameterSet
from common.runtime import guard, keyspace
from common.runtime.rerun_log import close_recording, open_recording
from common.runtime.supervise import EXIT_WORKER_DIED, Faults, Supervisor
from common.runtime.zenoh_session import SessionOptions, open_session, options_from_args

log = logging.getLogger("footstep")

#: Requests of ``concurrent`` queryables running or waiting for the worker pool; more are answered BUSY at once.
MAX_IN_FLIGHT = 64
#: The payload limit of a key that is not in the key space (a plugin's own keys).
DEFAULT_MAX_PAYLOAD = 1024 * 1024


@dataclass
class Reply:
    """A reply with an explicit key (for queryables on wildcard keys) or several replies to one query."""

    value: Any
    key: str | None = None


Handler = Callable[[Any, zenoh.Query], Any]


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


class Service:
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
                                                                      f"retry later"), _format_hint(q))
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
                fmt = _format_from_selector(q)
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
                    q.reply(_reply_key(q, key), codec.encode(r, fmt), encoding=zenoh.Encoding(codec.zenoh_encoding(fmt)))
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
        import time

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


def _reply_key(q: zenoh.Query, key: str) -> str:
    return key if "*" not in key else str(q.key_expr)


def _format_hint(q: zenoh.Query) -> str:
    """The reply format a query asks for, from its encoding alone (the payload is not read)."""
    try:
        enc = str(q.encoding) if q.payload is not None else ""
    except Exception:
        enc = ""
    return codec.JSON if "json" in enc.lower() else codec.MSGPACK


def _format_from_selector(q: zenoh.Query) -> str:
    try:
        fmt = q.parameters.get("format")
    except Exception:
        fmt = None
    return codec.JSON if fmt == "json" else codec.MSGPACK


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
