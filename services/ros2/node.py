"""The gateway's presence in a ROS 2 graph over rmw_zenoh: its node token and the publishers, subscriptions and
service servers it declares, each with its endpoint token, GID and sequence numbers.

A thin layer over a Zenoh session; what goes on the wire is defined in ``wire``. Samples and requests without a
valid attachment are dropped and counted, as rmw_zenoh drops them.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext as zext

from common.model.errors import ServiceError
from common.runtime import guard
from common.runtime.teardown import release_all
from services.ros2 import types, wire

log = logging.getLogger("footstep.ros2")
#: rmw_zenoh's heartbeat period for reliable transient-local publishers (sample miss detection), seconds.
HEARTBEAT_PERIOD = 1.0


@dataclass
class Endpoint:
    """One declared ROS entity: its data key, token and identity."""

    kind: str
    name: str
    type_name: str
    key: str
    token: str
    gid: bytes
    seq: wire.Sequencer


class RosNode:
    """One ROS 2 node on an open Zenoh session (which should have timestamping on, for transient-local topics)."""

    def __init__(self, session: zenoh.Session, *, domain: int, namespace: str, name: str, enclave: str = "/",
                 distro: str = "jazzy", node_id: int = 0):
        self.session = session
        self.distro = distro
        self.info = wire.NodeInfo(int(domain), str(session.info.zid()), node_id, namespace, name, enclave)
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._next_id = node_id + 1
        self._entities: list[Any] = []
        self.node_token = wire.node_token(self.info)
        self._entities.append(session.liveliness().declare_token(self.node_token))

    def qualified(self, name: str) -> str:
        return wire.qualified_name(self.info.namespace, name)

    def endpoint(self, kind: str, name: str, type_name: str, qos: wire.QoS) -> Endpoint:
        """Declare the token of a new endpoint (its entity id is the next of this node)."""
        with self._lock:
            eid = self._next_id
            self._next_id += 1
        fq = self.qualified(name)
        type_hash = types.type_hash(type_name, self.distro)
        token = wire.endpoint_token(self.info, eid, kind, fq, type_name, type_hash, qos)
        ep = Endpoint(kind, fq, type_name, wire.data_key(self.info.domain, fq, type_name, type_hash), token,
                      wire.gid(token), wire.Sequencer(wire.gid(token)))
        self._entities.append(self.session.liveliness().declare_token(token))
        return ep

    def publisher(self, name: str, type_name: str, qos: wire.QoS = wire.QOS_DEFAULT) -> RosPublisher:
        ep = self.endpoint("MP", name, type_name, qos)
        if qos.transient_local:
            miss = zext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=HEARTBEAT_PERIOD) \
                if qos.reliability == wire.RELIABLE else None
            pub = zext.declare_advanced_publisher(self.session, ep.key, cache=zext.CacheConfig(max(1, qos.depth)),
                                                  publisher_detection=True, sample_miss_detection=miss)
        else:
            pub = self.session.declare_publisher(ep.key)
        self._entities.append(pub)
        return RosPublisher(ep, pub)

    def subscription(self, name: str, type_name: str, callback: Callable[[bytes, wire.Attachment], None], *,
                     max_bytes: int, qos: wire.QoS = wire.QOS_DEFAULT) -> Endpoint:
        """Subscribe to a topic; ``callback`` gets the CDR bytes of each sample that has an attachment and fits
        ``max_bytes``. Anything else is dropped and counted (``counters``), never raised into Zenoh's thread. A
        transient-local one (``/tf_static``) also gets what publishers sent before it joined, from their caches."""
        ep = self.endpoint("MS", name, type_name, qos)

        def on_sample(s: zenoh.Sample) -> None:
            try:
                att = wire.Attachment.parse(s.attachment.to_bytes() if s.attachment is not None else None)
            except wire.WireError as e:
                self.count(f"{ep.name}: dropped (no valid attachment)", f"sample on {s.key_expr}: {e}")
                return
            try:
                guard.check_size(guard.payload_size(s.payload), max_bytes, ep.name)
                callback(s.payload.to_bytes(), att)
            except ServiceError as e:
                self.count(f"{ep.name}: dropped (too large)", e.message)
            except Exception as e:
                self.count(f"{ep.name}: dropped (handler failed)", f"{type(e).__name__}: {e}")

        if qos.transient_local:  # as rmw_zenoh: an AdvancedSubscriber that queries late publishers' caches
            sub = zext.declare_advanced_subscriber(
                self.session, ep.key, on_sample, subscriber_detection=True,
                history=zext.HistoryConfig(detect_late_publishers=True, max_samples=max(1, qos.depth)))
        else:
            sub = self.session.declare_subscriber(ep.key, on_sample)
        self._entities.append(sub)
        return ep

    def service(self, name: str, type_name: str, handler: Callable[[zenoh.Query, bytes, wire.Attachment], None], *,
                max_bytes: int, qos: wire.QoS = wire.QOS_DEFAULT) -> Endpoint:
        """A service server: a queryable declared complete, as rmw_zenoh's clients query with ALL_COMPLETE.

        ``handler`` gets the query (to answer with ``reply``, now or later) with the request's CDR and attachment.
        """
        ep = self.endpoint("SS", name, type_name, qos)

        def on_query(q: zenoh.Query) -> None:
            try:
                raw = q.attachment.to_bytes() if q.attachment is not None else None
                att = wire.Attachment.parse(raw)
            except wire.WireError as e:
                self.count(f"{ep.name}: dropped request (no valid attachment)", str(e))
                q.drop()
                return
            try:
                guard.check_size(guard.payload_size(q.payload), max_bytes, ep.name)
                handler(q, q.payload.to_bytes() if q.payload is not None else b"", att)
            except Exception as e:
                self.count(f"{ep.name}: request failed", f"{type(e).__name__}: {e}")
                q.drop()

        self._entities.append(self.session.declare_queryable(ep.key, on_query, complete=True))
        return ep

    @staticmethod
    def reply(q: zenoh.Query, payload: bytes, request: wire.Attachment) -> None:
        """Answer a request: the reply's attachment echoes its sequence number and client GID, stamped now."""
        try:
            att = wire.Attachment(request.sequence, time.time_ns(), request.gid).to_bytes()
            q.reply(q.key_expr, payload, attachment=att)
        finally:
            q.drop()

    def count(self, what: str, detail: str) -> None:
        """Count a dropped or refused message and log it (the first few in full, then every 100th)."""
        with self._lock:
            self.counters[what] += 1
            n = self.counters[what]
        if n <= 3 or n % 100 == 0:
            log.warning("ros2: %s (%d so far): %s", what, n, detail)

    def close(self) -> None:
        release_all(reversed(self._entities))
        self._entities.clear()


class RosPublisher:
    """Publishes CDR with rmw_zenoh's attachment (sequence numbers from 1 in steps of 1)."""

    def __init__(self, endpoint: Endpoint, publisher: Any):
        self.endpoint = endpoint
        self._pub = publisher
        self._lock = threading.Lock()

    def put(self, payload: bytes) -> None:
        with self._lock:  # sequence numbers leave in the order they were drawn
            self._pub.put(payload, attachment=self.endpoint.seq.next())
