"""A navigation's report: the counts the feedback and the CLI show, and how the navigation ended."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

#: the fields of a navigation's progress (``NavigationReport.progress``), which step control repeats in its feedback
PROGRESS_FIELDS = ("state", "goal", "distance_to_go_m", "replans", "stitched", "refused", "failed", "skipped", "walks",
                   "waits", "wait_s", "message", "waypoints")


@dataclass
class NavigationReport:
    """What a navigation did: the counts the feedback and the CLI show, and how it ended."""

    goal: list[float]
    state: str = "PLANNING"           # PLANNING, WALKING, WAITING, REACHED, FAILED, STOPPED
    message: str = ""
    reached: bool = False
    goal_error_m: float | None = None
    distance_to_go_m: float | None = None
    replans: int = 0                  # replans asked for while walking
    stitched: int = 0
    refused: int = 0                  # refused by step control
    failed: int = 0                   # no plan, a plan our own stitch check refused, or one that came too late
    skipped: int = 0                  # the plan already ends at the goal
    walks: int = 0
    waits: int = 0
    wait_s: float = 0.0
    max_wait_s: float = 0.0
    replan_ms: list[float] = field(default_factory=list)
    partial_plans: int = 0
    walk_id: int = -1
    unreachable: str = ""             # why the goal was given up as beyond reach (the goal check's reason word)
    duration_s: float = 0.0
    body_path_ms: list[float] = field(default_factory=list)  # round trips of the body path queries
    waypoints: dict[str, Any] | None = None  # {done, remaining, missed: [{index, reason_code, reason}]}; None: none
    events: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["events"] = d["events"][-20:]
        return d

    def progress(self) -> dict[str, Any]:
        """The short form for ``step_control/feedback`` and the CLI line."""
        return {k: getattr(self, k) for k in PROGRESS_FIELDS}

    def line(self) -> str:
        togo = f"{self.distance_to_go_m:.2f} m to go" if self.distance_to_go_m is not None else "distance unknown"
        if self.waypoints:
            w = self.waypoints
            togo += (f"; waypoints {len(w['done'])} passed, {len(w['missed'])} missed, "
                     f"{len(w['remaining'])} left")
        return (f"{self.state.lower()}: {togo}; replans {self.replans} (stitched {self.stitched}, refused "
                f"{self.refused}, failed {self.failed}, skipped {self.skipped}); waits {self.waits} "
                f"({self.wait_s:.2f} s)")


def clean_waypoints(obj: Any, limit: int = 64) -> dict[str, Any] | None:
    """A navigation's ``waypoints`` progress in the contract's form (plain values, at most ``limit`` of each), or
    None when ``obj`` is not that form; for a service repeating a client's progress."""
    if not isinstance(obj, dict):
        return None
    try:
        done = [int(i) for i in obj.get("done", [])][:limit]
        remaining = [int(i) for i in obj.get("remaining", [])][:limit]
        missed = [{"index": int(m["index"]), "reason_code": str(m.get("reason_code", ""))[:40],
                   "reason": str(m.get("reason", ""))[:200]} for m in obj.get("missed", [])][:limit]
    except (KeyError, TypeError, ValueError):
        return None
    return {"done": done, "remaining": remaining, "missed": missed}
