"""What the active step cost estimators are known to charge at least, so a heuristic can stay below it.

Each estimator may declare ``lower_bound() -> CostBound``: for any step it accepts, its cost is at least
``per_step + per_metre * (swing foot's horizontal travel) + per_radian * (swing foot's turn)``, and any
multiplier it applies is at least 1. The planner sums the declarations; one estimator that declares nothing
makes the sum unknown (``exact`` False), and a heuristic built on it no longer proves anything.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class CostBound:
    """cost(step) >= per_step + per_metre * travel + per_radian * turn, for every accepted step."""

    per_step: float = 0.0
    per_metre: float = 0.0
    per_radian: float = 0.0
    exact: bool = True

    def __add__(self, other: CostBound) -> CostBound:
        return CostBound(self.per_step + other.per_step, self.per_metre + other.per_metre,
                         self.per_radian + other.per_radian, self.exact and other.exact)


def combined(estimators: Iterable[object]) -> CostBound:
    """The sum of the estimators' declared bounds (``exact`` False if one declares none or a negative term)."""
    total = CostBound()
    for est in estimators:
        fn = getattr(est, "lower_bound", None)
        b = fn() if callable(fn) else None
        if b is None:
            total = total + CostBound(exact=False)
            continue
        if min(b.per_step, b.per_metre, b.per_radian) < 0:
            b = CostBound(max(b.per_step, 0.0), max(b.per_metre, 0.0), max(b.per_radian, 0.0), False)
        total = total + b
    return total
