"""What the executor tells: its states and the feedback of the current walk (``{ns}/step_control/feedback``)."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any


class State(str, Enum):
    NOT_READY = "NOT_READY"
    READY = "READY"
    ACTIVE = "ACTIVE"
    PAUSED = "PAUSED"
    FINISHED = "FINISHED"
    FAILED = "FAILED"


WALKING = (State.ACTIVE, State.PAUSED)
MAX_STEP_STATUS = 64
#: The latest performed steps whose planned and actual poses the feedback lists.
MAX_LANDINGS = 8

@dataclass
class Feedback:
    """Progress of the current (or last) walk, as published on ``{ns}/step_control/feedback``."""

    seq: int
    state: str
    walk_id: int
    plan_id: str
    last_performed: int
    currently_executing: int
    first_changeable: int
    queue_size: int
    queue_first: int
    queue_last: int
    pause_requested: bool
    stop_requested: bool
    stopped: bool
    recovered: bool
    error_code: str
    message: str
    controller: str
    stamp: float
    steps: list[dict[str, Any]] = field(default_factory=list)
    navigation: dict[str, Any] = field(default_factory=dict)
    landed_poses: str = ""
    landings: list[dict[str, Any]] = field(default_factory=list)
    hold: dict[str, Any] | None = None
    holds: dict[str, Any] = field(default_factory=dict)
    terrain_version: int = -1
    invalid_steps: list[dict[str, Any]] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


EventListener = Callable[[str, dict[str, Any]], None]
