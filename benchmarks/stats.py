"""The one definition of the summary figures every benchmark reports: median (p50) and p95.

A percentile is numpy's default (linear interpolation between the two nearest ranks), so p50 is the median and
a figure means the same in every table. Empty samples give None: a table prints "-", never a made-up number.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def percentile(xs: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile (0..100) of ``xs``; None when there is no sample."""
    if len(xs) == 0:
        return None
    return float(np.percentile(np.asarray(xs, dtype=float), q))


def p50(xs: Sequence[float]) -> float | None:
    return percentile(xs, 50.0)


def p95(xs: Sequence[float]) -> float | None:
    return percentile(xs, 95.0)


def summary(xs: Sequence[float], digits: int | None = None) -> dict[str, float | int | None]:
    """``{"median", "p95", "n"}`` of ``xs``, rounded to ``digits`` when given."""
    med, hi = p50(xs), p95(xs)
    if digits is not None:
        med = None if med is None else round(med, digits)
        hi = None if hi is None else round(hi, digits)
    return {"median": med, "p95": hi, "n": len(xs)}


def percentile_ms(seconds: Sequence[float], q: float, digits: int = 2) -> float | None:
    """The ``q``-th percentile of samples in seconds, in milliseconds rounded to ``digits``; None when empty."""
    v = percentile(seconds, q)
    return None if v is None else round(1e3 * v, digits)


def rss_mb(pid: int | None) -> float | None:
    """Resident memory of a process in MB (VmRSS of /proc/PID/status); None when it is gone."""
    if pid is None:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None
