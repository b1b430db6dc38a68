"""When step control first heard of each terrain map version, so that the step gate can tell how long ago the map
a verdict was made on was replaced (``step_control/map_check_lag``).

The planner takes each version a few tenths of a second after step control hears of it on ``terrain/update``
(the update's transfer, its fusion into the planner's replica, the check itself). A rule that wants a verdict on
the newest version only never catches up while versions come faster than that: the step stands, one version
behind, for as long as the map keeps changing. Bounding the verdict's age in time instead keeps the guarantee
a time can be given for: every step is sent on a map that was the newest one at most ``lag`` seconds ago.
"""
from __future__ import annotations

import math
import time

#: Versions remembered (a map changes a few times a second: about a minute of them).
KEPT = 256


class MapVersions:
    """The versions of one map id heard so far and when each was first heard (monotonic seconds)."""

    def __init__(self) -> None:
        self.heard: dict[int, float] = {}

    def clear(self) -> None:
        """Another map: its versions say nothing of the old one's."""
        self.heard.clear()

    def hear(self, version: int, now: float | None = None) -> None:
        """Version ``version`` was published (a heartbeat of a known version changes nothing)."""
        if version not in self.heard:
            self.heard[version] = time.monotonic() if now is None else now
            if len(self.heard) > KEPT:
                for v in sorted(self.heard)[:len(self.heard) - KEPT]:
                    del self.heard[v]

    def replaced_s(self, version: int, now: float | None = None) -> float:
        """Seconds since the map of ``version`` stopped being the newest one heard: 0 while it is; when the version
        right after it was never heard, since the last version up to it was heard (the longer of the two); inf
        when not even that is known."""
        now = time.monotonic() if now is None else now
        newer = [t for v, t in self.heard.items() if v > version]
        if not newer:
            return 0.0
        if version + 1 in self.heard:
            return now - min(newer)
        older = [t for v, t in self.heard.items() if v <= version]
        return now - max(older) if older else math.inf
