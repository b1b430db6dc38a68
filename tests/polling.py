"""Waiting in tests for a condition that another process or thread brings about."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout: float = 20.0, what: str = "condition", period: float = 0.1) -> T:
    """The first truthy value of ``predicate()``, polled every ``period`` s; AssertionError naming ``what`` when
    none came within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = predicate()
        if got:
            return got
        time.sleep(period)
    raise AssertionError(f"{what} not met within {timeout} s")
