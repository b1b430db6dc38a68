"""A walk's body path (``planner/body_path``): when a walk follows one (goals farther than the parameter set's
``body_path/min_distance``, or off the map), the candidate stances along it, the path re-asked as the map grows
(each new terrain version, at most every ``body_path_interval``), and NO_PATH: the target is walled off, so the
walk heads for the path's end (the reachable stance nearest it) and gives the target up there.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import numpy as np

from common.model.errors import ServiceError
from common.model.messages import Feet, Pose
from common.walking.navigation_link import BodyPathAnswer, NavigationLink, NavigationSettings

#: reason words of a NO_PATH that say the target is walled off (not TIMEOUT, nor OFF_MAP_LIMIT: a way may lie
#: beyond the search area)
GIVE_UP = ("ENCLOSED", "START_BLOCKED", "GOAL_BLOCKED")
#: s: least search time of a body path through the way out's point (two stretches; the planner checks its time
#: between them)
VIA_TIME = 1.0


def route_candidates(path: Sequence[Pose], origin: Pose, end: Pose, spacing: float, min_advance: float,
                     horizon: float) -> list[Pose]:
    """Stances along the polyline ``path`` like ``goal_choice.candidates`` along a line: ``end`` first, then every
    ``spacing`` back along the path from at most ``horizon`` ahead of the point nearest ``origin`` to
    ``min_advance`` ahead of it, each facing along the path."""
    if len(path) < 2:
        return [end]
    pts, seg, lens, cum = _polyline(path)
    s0, total = arc_position(path, origin), float(cum[-1])
    out = [end]
    s = min(total - spacing, s0 + horizon)
    while s >= s0 + min_advance - 1e-9:
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(lens) - 1)
        f = (s - cum[i]) / max(lens[i], 1e-12)
        x, y = pts[i] + f * seg[i]
        out.append(Pose.from_xyz_rpy(float(x), float(y), end.z, yaw=math.atan2(seg[i][1], seg[i][0])))
        s -= spacing
    return out


def _polyline(path: Sequence[Pose]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pts = np.array([[p.x, p.y] for p in path], dtype=float)
    seg = pts[1:] - pts[:-1]
    lens = np.hypot(seg[:, 0], seg[:, 1])
    return pts, seg, lens, np.concatenate([[0.0], np.cumsum(lens)])


def arc_position(path: Sequence[Pose], p: Pose) -> float:
    """How far along the polyline ``path`` (metres from its start) the point nearest ``p`` lies."""
    return _nearest(path, p)[0]


def route_offset(path: Sequence[Pose], p: Pose) -> float:
    """How far ``p`` lies from the polyline ``path`` (metres to its nearest point; from the only point of a
    one-point path)."""
    return _nearest(path, p)[1]


def _nearest(path: Sequence[Pose], p: Pose) -> tuple[float, float]:
    """(arc position, distance) of the point of ``path`` nearest ``p``."""
    if len(path) < 2:
        return 0.0, (math.hypot(p.x - path[0].x, p.y - path[0].y) if path else 0.0)
    pts, seg, lens, cum = _polyline(path)
    o = np.array([p.x, p.y])
    t = np.clip(np.einsum("ij,ij->i", o - pts[:-1], seg) / np.maximum(lens ** 2, 1e-12), 0.0, 1.0)
    gap = np.hypot(*(pts[:-1] + t[:, None] * seg - o).T)
    k = int(np.argmin(gap))
    return float(cum[k] + t[k] * lens[k]), float(gap[k])


def _same(a: Pose, b: Pose) -> bool:
    return abs(a.x - b.x) < 1e-6 and abs(a.y - b.y) < 1e-6


class BodyRoute:
    """The latest body path of one navigation towards one target, asked now (``ask``, the robot stands) or in
    the background as the map grows (``refresh``); what it means for the walk (``path_for``, ``no_path``). An
    answer that ran out of time (TIMEOUT, a loaded planner) keeps the last path found to the same target. A walk
    that was stuck keeps its way out (``escape``, ``via``)."""

    def __init__(self, link: NavigationLink, cfg: NavigationSettings):
        self.link, self.cfg = link, cfg
        self.answer: BodyPathAnswer | None = None
        self.target: Pose | None = None
        self.error = ""
        self.round_trips_ms: list[float] = []
        self.news = False  # an answer came in the background that the walk has not looked at yet
        self.engaged = False  # the walk has tried stances along the body path: keep it fresh as the map grows
        self._asked_version = -2
        self._asked_at = -math.inf
        self._busy = False
        self._lock = threading.Lock()
        self._distance: float | None = cfg.body_path_distance
        self.escape: tuple[Pose, list[Pose]] | None = None  # (target, path): the way the walk leaves a dead end by

    def distance(self) -> float:
        if self._distance is None:
            self._distance = float(self.link.body_path_distance())
        return self._distance

    def wanted(self, stance: Feet, target: Pose) -> bool:
        """Whether the walk to ``target`` follows a body path: a target farther than the set's distance."""
        c = stance.center()
        return math.hypot(target.x - c.x, target.y - c.y) > self.distance()

    def ask(self, stance: Feet, target: Pose, version: int | None = None,
            commit: bool = False) -> BodyPathAnswer | None:
        """The body path from ``stance`` to ``target`` now (None, with ``error`` said, when the planner gave none).

        ``commit`` (the walk is stuck: a dead end seen late) keeps the path found as the way the walk leaves by:
        later questions go through its point ``route_horizon`` ahead (``via``) while that gives a path, so that a
        dead end whose cap the rolling window has dropped behind the robot does not draw the walk back in."""
        with self._lock:
            self._asked_version = version if version is not None else self.link.map_version()
            self._asked_at = time.monotonic()
        via = self.via(stance, target)
        if via is not None:
            ans = self._query(stance, target, [via], max(self.cfg.body_path_time, VIA_TIME))
            if ans is None:
                return None
            if ans.found or ans.reason_code == "TIMEOUT":
                self._take(ans, target, True)
                return ans
            with self._lock:
                self.escape = None  # the way out is closed now: the free answer says where to go
        ans = self._query(stance, target, [], self.cfg.body_path_time)
        if ans is not None:
            self._take(ans, target, commit)
        return ans

    def _query(self, stance: Feet, target: Pose, via: list[Pose], max_time: float) -> BodyPathAnswer | None:
        try:
            ans = self.link.body_path(stance, target, via, max_time=max_time)
        except ServiceError as e:
            self.error = e.message
            return None
        with self._lock:
            self.round_trips_ms = (self.round_trips_ms + [1000.0 * ans.round_trip_s])[-200:]
        return ans

    def _take(self, ans: BodyPathAnswer, target: Pose, commit: bool) -> None:
        """Keep ``ans`` as the latest answer for ``target`` (and, ``commit`` and found, as the way the walk leaves by)."""
        with self._lock:
            same = self.target is not None and _same(self.target, target) and self.answer is not None
            if same and ans.reason_code == "TIMEOUT" and self.answer.found:
                return  # out of time says nothing of the way: the last path found still leads there
            if not same or self.answer.terrain_version <= ans.terrain_version:
                self.answer, self.target, self.error = ans, target.copy(), ""
            if commit and ans.found and len(ans.path) >= 2:
                self.escape = (target.copy(), list(ans.path))

    def via(self, stance: Feet, target: Pose) -> Pose | None:
        """The point ``route_horizon`` ahead of ``stance`` along the way the walk leaves by, for ``target``; None
        without one, or once the robot is within that of its end (the way is then let go)."""
        with self._lock:
            if self.escape is None or not _same(self.escape[0], target):
                return None
            path = self.escape[1]
        _, seg, lens, cum = _polyline(path)
        s = arc_position(path, stance.center()) + self.cfg.route_horizon
        if s >= float(cum[-1]) - 1e-9:
            with self._lock:
                self.escape = None
            return None
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(lens) - 1)
        f = (s - cum[i]) / max(lens[i], 1e-12)
        x, y = path[i].x + f * seg[i][0], path[i].y + f * seg[i][1]
        return Pose.from_xyz_rpy(float(x), float(y), path[i].z, yaw=math.atan2(seg[i][1], seg[i][0]))

    def refresh(self, stance: Feet, target: Pose, version: int, commit: bool = False) -> None:
        """Ask again in the background when the map grew since the last question and the interval has passed."""
        with self._lock:
            if self._busy or version == self._asked_version or \
                    time.monotonic() - self._asked_at < self.cfg.body_path_interval:
                return
            self._busy = True

        def run() -> None:
            try:
                if self.ask(stance, target, version, commit) is not None:
                    self.news = True
            finally:
                with self._lock:
                    self._busy = False
        threading.Thread(target=run, name="navigation-body-path", daemon=True).start()

    def _for(self, target: Pose) -> BodyPathAnswer | None:
        with self._lock:
            if self.answer is None or self.target is None or not _same(self.target, target):
                return None
            return self.answer

    def path_for(self, target: Pose) -> list[Pose] | None:
        """The latest body path found to ``target``, if any."""
        ans = self._for(target)
        return list(ans.path) if ans is not None and ans.found and len(ans.path) >= 2 else None

    def describe(self, target: Pose) -> str:
        """What the latest body path to ``target`` said, in a few words (for a walk that found no stance)."""
        ans = self._for(target)
        if ans is None:
            return f"no body path: {self.error}" if self.error else "no body path asked"
        if ans.found:
            return f"body path {ans.length_m:.1f} m, {100 * ans.known_fraction:.0f} % mapped (map version " \
                   f"{ans.terrain_version})"
        return f"body path {ans.status} {ans.reason_code}: {ans.reason}"[:200]

    def no_path(self, target: Pose) -> BodyPathAnswer | None:
        """The latest answer for ``target`` when it says the target is walled off (a give-up reason word)."""
        ans = self._for(target)
        return ans if ans is not None and not ans.found and ans.reason_code in GIVE_UP else None

    def end(self, target: Pose) -> Pose | None:
        """Where a walk to a walled-off ``target`` stops: its NO_PATH path's end (None: no such answer)."""
        ans = self.no_path(target)
        return ans.path[-1].copy() if ans is not None and ans.path else None
