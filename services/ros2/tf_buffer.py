"""A transform buffer as tf2 keeps one: the tree of frames from ``/tf`` and ``/tf_static``, looked up at a time.

Static transforms are kept for ever; dynamic ones for ``cache_s`` (tf2's default, 10 s) behind the newest of
their frame. A lookup at a time interpolates each link of the chain between the two samples around it (linear
translation, slerp rotation) and composes the chain through the frames' common ancestor; time 0 means the
latest time every dynamic link of the chain has (tf2's latest common time). A lookup never extrapolates: a
time older than a link's oldest sample is ``TooOld``, one newer than its newest ``NotYet`` (``wait`` waits
for it). No ROS, no Zenoh: the gateway feeds it from TFMessage samples.
"""
from __future__ import annotations

import bisect
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from common.model import geometry as geo

#: tf2's default cache length, seconds
DEFAULT_CACHE_S = 10.0
#: frames one buffer holds at most (a flood of made-up frame names must not grow it without end)
MAX_FRAMES = 10_000
#: samples one dynamic frame keeps at most (10 s at 1 kHz)
MAX_SAMPLES = 10_000
#: longest parent chain followed before the tree is called a loop
MAX_DEPTH = 1_000


class TfError(LookupError):
    """A transform the buffer cannot give; the message says why in words a ROS user knows."""


class UnknownFrame(TfError):
    """A frame no transform names, as child or parent."""


class NotConnected(TfError):
    """Two frames of different trees."""


class TooOld(TfError):
    """A time older than what a link of the chain still holds (the cache length, or before its first sample)."""


class NotYet(TfError):
    """A time newer than a link's newest sample: it may still come."""


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``parent <- child``: a point ``p`` in the child frame is ``rotation * p + translation`` in
    the parent frame. Quaternion in ROS order [x, y, z, w]."""

    translation: np.ndarray
    rotation: np.ndarray

    @classmethod
    def identity(cls) -> Transform:
        return cls(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    @classmethod
    def of(cls, translation: object, rotation: object) -> Transform:
        """A transform from any three numbers and any quaternion (normalised); ValueError if not finite or zero."""
        t = np.asarray(translation, dtype=float).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ValueError("the translation is not finite")
        return cls(t, geo.normalize_quat(np.asarray(rotation, dtype=float).reshape(4)))

    def __mul__(self, other: Transform) -> Transform:
        """``self * other``: ``other`` first, then ``self`` (``a <- b`` times ``b <- c`` is ``a <- c``)."""
        p, q = geo.compose(self.translation, self.rotation, other.translation, other.rotation)
        return Transform(p, q / np.linalg.norm(q))

    def inverse(self) -> Transform:
        p, q = geo.inverse(self.translation, self.rotation)
        return Transform(p, q)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points ``(N, 3)`` of the child frame in the parent frame (float64)."""
        return np.asarray(points, dtype=float) @ geo.rot_matrix_from_quat(self.rotation).T + self.translation


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """The unit quaternion ``s`` of the way from ``q0`` to ``q1`` along the shorter arc."""
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:  # nearly the same rotation: linear, then normalised (sin(theta) would vanish)
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    k = math.sin(theta)
    return (math.sin((1.0 - s) * theta) / k) * q0 + (math.sin(s * theta) / k) * q1


def interpolate(a: Transform, b: Transform, s: float) -> Transform:
    """The transform ``s`` of the way from ``a`` to ``b``: linear translation, slerp rotation."""
    return Transform(a.translation + s * (b.translation - a.translation), slerp(a.rotation, b.rotation, s))


def frame_name(name: str) -> str:
    """A frame id as tf2 compares it: without a leading ``/``."""
    return name.lstrip("/")


@dataclass
class _Link:
    """What the buffer knows of one child frame: its parent and its samples (one, for a static link)."""

    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    values: list[Transform] = field(default_factory=list)
    received: float = 0.0  # monotonic time of the last sample

    def at(self, stamp_ns: int, child: str) -> Transform:
        if self.static:
            return self.values[0]
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            return self.values[i]
        if i == 0:
            raise TooOld(f"{self.parent} -> {child} at {stamp_ns * 1e-9:.3f} s is older than its oldest sample "
                         f"({self.stamps[0] * 1e-9:.3f} s, {(self.stamps[0] - stamp_ns) * 1e-9:.3f} s later)")
        if i == len(self.stamps):
            raise NotYet(f"{self.parent} -> {child} at {stamp_ns * 1e-9:.3f} s is newer than its newest sample "
                         f"({self.stamps[-1] * 1e-9:.3f} s, {(stamp_ns - self.stamps[-1]) * 1e-9:.3f} s before)")
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        return interpolate(self.values[i - 1], self.values[i], (stamp_ns - t0) / (t1 - t0))


class TransformBuffer:
    """The frames of one TF tree (or several), thread-safe: ``set`` from the subscriptions, ``lookup`` anywhere."""

    def __init__(self, cache_s: float = DEFAULT_CACHE_S):
        if not 0.0 < cache_s <= 3600.0:
            raise ValueError(f"the TF cache length must be within (0, 3600] s, not {cache_s}")
        self.cache_ns = int(cache_s * 1e9)
        self._links: dict[str, _Link] = {}
        self._cv = threading.Condition()

    # ------------------------------------------------------------ filling

    def set(self, parent: str, child: str, stamp_ns: int, transform: Transform, static: bool = False) -> None:
        """Add one transform ``parent <- child`` at ``stamp_ns``; ValueError for one tf2 would refuse too (an empty
        or self-parented frame, a negative stamp) or for a new frame beyond ``MAX_FRAMES``."""
        parent, child = frame_name(parent), frame_name(child)
        if not parent or not child:
            raise ValueError("a transform needs a parent frame_id and a child_frame_id")
        if parent == child:
            raise ValueError(f"frame {child!r} cannot be its own parent")
        if stamp_ns < 0:
            raise ValueError(f"the stamp of {parent} -> {child} is negative")
        with self._cv:
            link = self._links.get(child)
            if link is None and len(self._links) >= MAX_FRAMES:
                raise ValueError(f"the buffer holds {MAX_FRAMES} frames already; {child!r} is not added")
            if link is None or link.parent != parent or link.static != static:
                link = self._links[child] = _Link(parent, static)  # a new parent or kind starts afresh
            if static:
                link.stamps, link.values = [stamp_ns], [transform]
            else:
                i = bisect.bisect_left(link.stamps, stamp_ns)
                if i < len(link.stamps) and link.stamps[i] == stamp_ns:
                    link.values[i] = transform
                else:
                    link.stamps.insert(i, stamp_ns)
                    link.values.insert(i, transform)
                cut = max(bisect.bisect_left(link.stamps, link.stamps[-1] - self.cache_ns),
                          len(link.stamps) - MAX_SAMPLES)
                if cut > 0:
                    del link.stamps[:cut], link.values[:cut]
            link.received = time.monotonic()
            self._cv.notify_all()

    # ------------------------------------------------------------ looking up

    def lookup(self, target: str, source: str, stamp_ns: int = 0) -> Transform:
        """``target <- source`` at ``stamp_ns`` (0: the chain's latest common time); a TfError says why not."""
        with self._cv:
            return self._lookup(frame_name(target), frame_name(source), int(stamp_ns))

    def wait(self, target: str, source: str, stamp_ns: int, timeout: float) -> Transform:
        """``lookup``, waiting up to ``timeout`` s for a transform that is not there yet (a newer sample, a frame
        not published yet); ``TooOld`` at once, since waiting cannot mend it."""
        deadline = time.monotonic() + timeout
        target, source = frame_name(target), frame_name(source)
        with self._cv:
            while True:
                try:
                    return self._lookup(target, source, int(stamp_ns))
                except TooOld:
                    raise
                except TfError:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise
                    self._cv.wait(left)

    def _lookup(self, target: str, source: str, stamp_ns: int) -> Transform:
        if target == source:
            if not self._known(target):
                raise UnknownFrame(f"frame {target!r} is not in the TF tree ({self._tree_words()})")
            return Transform.identity()
        up_source, up_target = self._chain(source), self._chain(target)
        on_target = {f: i for i, f in enumerate(up_target)}
        common = next((i for i, f in enumerate(up_source) if f in on_target), None)
        if common is None:
            raise NotConnected(f"frames {target!r} and {source!r} are not connected: their trees' roots are "
                               f"{up_target[-1]!r} and {up_source[-1]!r}")
        src_links = up_source[:common]
        tgt_links = up_target[:on_target[up_source[common]]]
        if stamp_ns == 0:
            newest = [self._links[f].stamps[-1] for f in src_links + tgt_links if not self._links[f].static]
            stamp_ns = min(newest) if newest else 0
        return self._up(tgt_links, stamp_ns).inverse() * self._up(src_links, stamp_ns)

    def _up(self, frames: list[str], stamp_ns: int) -> Transform:
        """``ancestor <- frames[0]`` through the links of ``frames`` (each one's parent is the next)."""
        out = Transform.identity()
        for f in frames:
            out = self._links[f].at(stamp_ns, f) * out
        return out

    def _chain(self, frame: str) -> list[str]:
        """``frame``, its parent, its parent's parent, ... up to the root."""
        if not self._known(frame):
            raise UnknownFrame(f"frame {frame!r} is not in the TF tree ({self._tree_words()})")
        out = [frame]
        while out[-1] in self._links:
            out.append(self._links[out[-1]].parent)
            if len(out) > MAX_DEPTH or out[-1] == frame:
                raise TfError(f"the TF tree has a loop through {frame!r}")
        return out

    def _known(self, frame: str) -> bool:
        return frame in self._links or any(link.parent == frame for link in self._links.values())

    def _tree_words(self) -> str:
        if not self._links:
            return "no transform received yet"
        names = sorted(self._links)
        more = f", and {len(names) - 8} more" if len(names) > 8 else ""
        return f"it has {', '.join(names[:8])}{more}"

    # ------------------------------------------------------------ reporting

    def frames(self) -> dict[str, dict[str, object]]:
        """Every child frame: its parent, static or not, its samples' time span and how long ago the last came."""
        now = time.monotonic()
        with self._cv:
            return {child: {"parent": link.parent, "static": link.static, "samples": len(link.stamps),
                            "span_s": round((link.stamps[-1] - link.stamps[0]) * 1e-9, 3),
                            "age_s": round(now - link.received, 3)}
                    for child, link in sorted(self._links.items())}

    def __len__(self) -> int:
        with self._cv:
            return len(self._links)
