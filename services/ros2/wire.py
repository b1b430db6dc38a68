"""rmw_zenoh's wire format: data keys, liveliness tokens and their QoS field, GIDs and the 33-byte attachment.

Pure functions and small data classes, no session: what a ROS 2 node running rmw_zenoh expects to see on
Zenoh (Jazzy and Kilted releases, zenoh 1.x). The facts are from rmw_zenoh's design document and its
``liveliness_utils.cpp`` / ``attachment_helpers.cpp``; the tests check them against the document's examples.
"""
from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass, field

import xxhash

PREFIX = "@ros2_lv"
#: The type hash Humble's rmw_zenoh writes in keys and tokens instead of a real one.
HUMBLE_HASH = "TypeHashNotSupported"
KINDS = ("NN", "MP", "MS", "SS", "SC")
NODE_CHUNKS = 9
ENDPOINT_CHUNKS = (13, 14)  # 14: Rolling's buffer endpoints carry one more chunk
ATTACHMENT = struct.Struct("<qqB16s")
GID_SIZE = 16

RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
LIVELINESS_AUTOMATIC = 1
#: rmw_zenoh's default history depth (what an empty depth field means).
DEFAULT_DEPTH = 42


class WireError(ValueError):
    """A token, key or attachment that rmw_zenoh would not accept."""


def mangle(name: str) -> str:
    """A name as one key chunk: every ``/`` becomes ``%``; an empty name is ``%``."""
    return name.replace("/", "%") if name else "%"


def demangle(chunk: str) -> str:
    return chunk.replace("%", "/")


def dds_type(type_name: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_`` (also srv and action parts)."""
    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise WireError(f"type name {type_name!r} is not pkg/kind/Name")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type(dds: str) -> str:
    """The inverse of ``dds_type``."""
    pkg, kind, _, name = dds.split("::")
    if not name.endswith("_"):
        raise WireError(f"{dds!r} is not a DDS type name")
    return f"{pkg}/{kind}/{name[:-1]}"


def qualified_name(namespace: str, name: str) -> str:
    """The fully qualified ROS name of ``name`` in ``namespace`` (an absolute ``name`` stays as it is)."""
    if name.startswith("/"):
        return "/" + name.strip("/")
    ns = namespace.strip("/")
    return "/" + "/".join(p for p in (ns, name.strip("/")) if p)


def data_key(domain: int, fq_name: str, type_name: str, type_hash: str) -> str:
    """The Zenoh key of a topic or service: ``<domain>/<name without outer slashes>/<dds type>/<hash>``."""
    name = fq_name.strip("/")
    if not name:
        raise WireError("a topic or service needs a name")
    return f"{int(domain)}/{name}/{dds_type(type_name)}/{type_hash}"


@dataclass(frozen=True)
class QoS:
    """The QoS of an endpoint as rmw_zenoh writes it into a token; durations in (seconds, nanoseconds), None infinite."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = DEFAULT_DEPTH
    deadline: tuple[int, int] | None = None
    lifespan: tuple[int, int] | None = None
    liveliness: int = LIVELINESS_AUTOMATIC
    lease: tuple[int, int] | None = None

    @property
    def transient_local(self) -> bool:
        return self.durability == TRANSIENT_LOCAL

    def to_field(self) -> str:
        """The token's QoS chunk; a value equal to rmw_zenoh's default is written empty."""
        d = QoS()

        def v(value: int, default: int) -> str:
            return "" if value == default else str(int(value))

        def dur(value: tuple[int, int] | None) -> str:
            return "," if value is None else f"{int(value[0])},{int(value[1])}"

        return ":".join([v(self.reliability, d.reliability), v(self.durability, d.durability),
                         f"{v(self.history, d.history)},{v(self.depth, d.depth)}", dur(self.deadline),
                         dur(self.lifespan), f"{v(self.liveliness, d.liveliness)},{dur(self.lease)}"])

    @classmethod
    def parse(cls, text: str) -> QoS:
        """A token's QoS chunk; WireError when it does not follow rmw_zenoh's grammar."""
        parts = text.split(":")
        if len(parts) != 6:
            raise WireError(f"QoS field {text!r} has {len(parts)} ':'-separated parts, not 6")
        rel, dura, hist, deadline, lifespan, live = parts
        history = hist.split(",")
        liveliness = live.split(",")
        if len(history) != 2 or len(liveliness) != 3:
            raise WireError(f"QoS field {text!r}: history needs 'kind,depth' and liveliness 'kind,s,ns'")
        d = cls()
        reliability = _int(rel, d.reliability, (RELIABLE, BEST_EFFORT), "reliability")
        durability = _int(dura, d.durability, (TRANSIENT_LOCAL, VOLATILE), "durability")
        kind = _int(history[0], d.history, (KEEP_LAST, KEEP_ALL), "history")
        depth = _int(history[1], d.depth, None, "depth")
        return cls(reliability, durability, kind, depth, _duration(deadline), _duration(lifespan),
                   _int(liveliness[0], d.liveliness, None, "liveliness"), _duration(",".join(liveliness[1:])))


def _int(text: str, default: int, allowed: tuple[int, ...] | None, what: str) -> int:
    if text == "":
        return default
    if not text.isdigit():
        raise WireError(f"QoS {what} {text!r} is not a number")
    value = int(text)
    if allowed is not None and value not in allowed:
        raise WireError(f"QoS {what} {value} is not one of {allowed}")
    return value


def _duration(text: str) -> tuple[int, int] | None:
    parts = text.split(",")
    if len(parts) != 2:
        raise WireError(f"QoS duration {text!r} is not 's,ns'")
    if parts == ["", ""]:
        return None
    if not all(p.isdigit() for p in parts):
        raise WireError(f"QoS duration {text!r} is not two numbers")
    return int(parts[0]), int(parts[1])


#: RViz-style defaults: reliable volatile depth 10; sensor data; latched (transient local, depth 1).
QOS_DEFAULT = QoS(depth=10)
QOS_SENSOR = QoS(reliability=BEST_EFFORT, depth=5)
QOS_LATCHED = QoS(durability=TRANSIENT_LOCAL, depth=1)


@dataclass(frozen=True)
class NodeInfo:
    """Who the gateway is in the ROS graph."""

    domain: int
    zid: str
    node_id: int
    namespace: str  # "/" or "/humanoid"
    name: str
    enclave: str = "/"


def node_token(node: NodeInfo) -> str:
    """The node's NN token: ``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``."""
    return "/".join([PREFIX, str(node.domain), node.zid, str(node.node_id), str(node.node_id), "NN",
                     _path_chunk(node.enclave), _path_chunk(node.namespace), node.name])


def endpoint_token(node: NodeInfo, entity_id: int, kind: str, fq_name: str, type_name: str, type_hash: str,
                   qos: QoS) -> str:
    """An endpoint token (MP, MS, SS, SC) of ``node``; ``fq_name`` is the fully qualified topic/service name."""
    if kind not in KINDS[1:]:
        raise WireError(f"endpoint kind {kind!r} is not one of {KINDS[1:]}")
    return "/".join([PREFIX, str(node.domain), node.zid, str(node.node_id), str(entity_id), kind,
                     _path_chunk(node.enclave), _path_chunk(node.namespace), node.name,
                     mangle(fq_name), dds_type(type_name), type_hash, qos.to_field()])


def _path_chunk(path: str) -> str:
    """A namespace or enclave as a chunk: ``/`` (or empty) is ``%``, ``/humanoid`` is ``%humanoid``."""
    inner = path.strip("/")
    return mangle("/" + inner) if inner else "%"


@dataclass(frozen=True)
class Token:
    """A parsed liveliness token."""

    domain: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node: str
    name: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: QoS | None = None


def parse_token(key: str) -> Token:
    """A liveliness token by rmw_zenoh's rules (chunk count, no empty chunk, a QoS field that parses)."""
    chunks = key.split("/")
    if not chunks or chunks[0] != PREFIX:
        raise WireError(f"{key!r} does not start with {PREFIX}")
    if any(c == "" for c in chunks):
        raise WireError(f"{key!r} has an empty chunk")
    if len(chunks) < NODE_CHUNKS:
        raise WireError(f"{key!r} has {len(chunks)} chunks, fewer than {NODE_CHUNKS}")
    kind = chunks[5]
    if kind not in KINDS:
        raise WireError(f"{key!r}: unknown entity kind {kind!r}")
    if not chunks[1].isdigit():
        raise WireError(f"{key!r}: domain {chunks[1]!r} is not a number")
    base = dict(domain=int(chunks[1]), zid=chunks[2], node_id=chunks[3], entity_id=chunks[4], kind=kind,
                enclave=demangle(chunks[6]), namespace=demangle(chunks[7]), node=chunks[8])
    if kind == "NN":
        if len(chunks) != NODE_CHUNKS:
            raise WireError(f"node token {key!r} has {len(chunks)} chunks, not {NODE_CHUNKS}")
        return Token(**base)
    if len(chunks) not in ENDPOINT_CHUNKS:
        raise WireError(f"endpoint token {key!r} has {len(chunks)} chunks, not {' or '.join(map(str, ENDPOINT_CHUNKS))}")
    return Token(**base, name=demangle(chunks[9]), type_name=chunks[10], type_hash=chunks[11],
                 qos=QoS.parse(chunks[12]))


def gid(token: str) -> bytes:
    """An entity's 16-byte GID: XXH3-128 of its token, low 64 bits first, little-endian."""
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to every sample, query and reply."""

    sequence: int
    timestamp_ns: int
    gid: bytes

    def to_bytes(self) -> bytes:
        return ATTACHMENT.pack(self.sequence, self.timestamp_ns, GID_SIZE, self.gid)

    @classmethod
    def parse(cls, data: bytes | None) -> Attachment:
        """WireError for a missing attachment or one in another layout (such as the pre-0.2.4 key/value one)."""
        if data is None:
            raise WireError("the sample has no attachment")
        if len(data) != ATTACHMENT.size:
            raise WireError(f"attachment of {len(data)} bytes, not {ATTACHMENT.size}")
        seq, ts, n, g = ATTACHMENT.unpack(data)
        if n != GID_SIZE:
            raise WireError(f"attachment GID length byte is {n}, not {GID_SIZE}")
        return cls(seq, ts, g)


@dataclass
class Sequencer:
    """Per-entity sequence numbers: from 1 in steps of 1 (gaps are reported as lost messages)."""

    gid: bytes
    _next: int = 1
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def next(self) -> bytes:
        """The attachment of this entity's next sample or request, stamped now."""
        with self._lock:
            seq = self._next
            self._next += 1
        return Attachment(seq, time.time_ns(), self.gid).to_bytes()
