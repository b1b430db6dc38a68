"""The service base: a Zenoh session with validated queryables, publishers, a liveliness token and clean shutdown.

A handler receives the decoded, schema-validated request and returns the reply object; any exception it
raises becomes an error reply (``{"error": {code, message, path}}`` via ``reply_err``) and the service
goes on answering. Replies use the request's format (msgpack or JSON).
"""
from __future__ import annotations

import argparse
import logging
import signal
import threading
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

from common.model import codec
from common.runtime import guard, keyspace
from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.params import ParameterError, ParameterSet
from common.runtime.rerun_log import close_recording, open_recording
from common.model.schemas import validate
from common.runtime.zenoh_session import SessionOptions, open_session, options_from_args

log = logging.getLogger("footstep")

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

    def __init__(self, query: zenoh.Query, fmt: str, service: "Service"):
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

        def on_query(q: zenoh.Query) -> None:
            if concurrent:
                try:
                    self._pool.submit(answer, q)
                except RuntimeError:
                    self._reply_error(q, ServiceError(ErrorCode.BUSY, "service is shutting down"), codec.MSGPACK)
            else:
                answer(q)

        qbl = self.session.declare_queryable(key, on_query)
        self._entities.append(qbl)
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
        except ServiceError as e:
            self._reply_error(q, e, fmt)
        except codec.DecodeError as e:
            self._reply_error(q, ServiceError(ErrorCode.INVALID_REQUEST, guard.shorten(str(e))), fmt)
        except ParameterError as e:
            self._reply_error(q, ServiceError(ErrorCode.INVALID_PARAMETERS, str(e)), fmt)
        except (ValueError, KeyError, TypeError) as e:
            msg = f"missing field {e}" if isinstance(e, KeyError) else str(e)
            self._reply_error(q, ServiceError(ErrorCode.INVALID_REQUEST, msg), fmt)
        except Exception as e:  # a bug must not take the service down; the client learns what happened
            log.error("%s: handler for %s failed:\n%s", self.name, key, traceback.format_exc())
            self._reply_error(q, ServiceError(ErrorCode.INTERNAL, f"{type(e).__name__}: {e}"), fmt)
        finally:
            if not handed_over:
                q.drop()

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
            except Exception:
                self.dropped_samples += 1
                log.warning("%s: dropped a sample on %s:\n%s", self.name, s.key_expr, traceback.format_exc())

        if handler is not None:
            sub = self.session.declare_subscriber(self.key(suffix), handler)
        else:
            sub = self.session.declare_subscriber(self.key(suffix), on_sample)
        self._entities.append(sub)
        return sub

    def on_param_set(self, role: str, callback: Callable[[ParameterSet], None]) -> None:
        """Follow the active parameter set of ``role``: now (by query, for late joiners) and on every change."""
        def apply(obj: Any) -> None:
            try:
                ps = ParameterSet.from_dict(obj["parameter_set"] if "parameter_set" in obj else obj)
            except (KeyError, TypeError, ValueError):
                log.warning("%s: ignored a malformed param-set message", self.name)
                return
            callback(ps)

        self.subscribe(f"params/active/{role}", apply)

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
        if self._token is None and not self._closed:
            self._token = self.session.liveliness().declare_token(self.key(f"alive/{self.name}"))

    def run(self, on_stop: Callable[[], None] | None = None) -> None:
        """Announce readiness, block until SIGINT/SIGTERM (or ``stop()``), then close cleanly.

        ``on_stop`` runs after the stop and before the session closes: the place to finish work that still
        publishes, or to save state.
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
        self._pool.shutdown(wait=False, cancel_futures=True)
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:
                pass
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                pass
        close_recording(self.rr)
        if self._owns_session:
            try:
                self.session.close()
            except Exception:
                pass


def _reply_key(q: zenoh.Query, key: str) -> str:
    return key if "*" not in key else str(q.key_expr)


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
