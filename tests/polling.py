"""Waiting in tests for a condition that another process or thread brings about."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def wait_until(read: Callable[[], T], timeout: float = 20.0, what: str = "condition", period: float = 0.1,
               accept: Callable[[T], Any] = bool) -> T:
    """The first value of ``read()`` that ``accept`` takes (by default: the first truthy one), polled every
    ``period`` s; AssertionError naming ``what`` and the last value read when none came within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    got: Any = None
    while time.monotonic() < deadline:
        got = read()
        if accept(got):
            return got
        time.sleep(period)
    raise AssertionError(f"{what} not met within {timeout} s; last {repr(got)[:300]}")
