"""Tearing down what a component declared or opened, going on past the parts that fail: a closing Zenoh session
may already have dropped some of its entities, and one that fails must not keep the rest alive."""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def release_all(items: Iterable[Any], method: str = "undeclare") -> None:
    """Call ``method`` on every item, ignoring failures: ``undeclare`` for Zenoh entities (subscribers,
    publishers, queryables, liveliness tokens), ``close`` for sessions."""
    for item in items:
        try:
            getattr(item, method)()
        except Exception:
            pass
