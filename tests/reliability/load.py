"""Concurrent plan requests against a running planner: every one must be answered with a plan or BUSY."""
from __future__ import annotations

import statistics
import threading
import time
from typing import Any

from common.model.errors import ServiceError
from common.runtime.client import FootstepClient


def concurrent_plans(client: FootstepClient, request: dict[str, Any], n: int = 100,
                     timeout: float = 30.0) -> dict[str, Any]:
    """Send ``n`` plan requests at once; counts by outcome and the latency of each kind (ms)."""
    outcomes: list[tuple[str, float]] = []
    lock = threading.Lock()
    go = threading.Event()

    def one(i: int) -> None:
        req = dict(request, id=f"load-{i}")
        go.wait()
        t0 = time.perf_counter()
        try:
            res = client.plan(req, timeout=timeout)
            kind = "plan" if res.get("plan", {}).get("steps") else "empty"
        except ServiceError as e:
            kind = e.code.value
        with lock:
            outcomes.append((kind, (time.perf_counter() - t0) * 1000.0))

    threads = [threading.Thread(target=one, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    t0 = time.perf_counter()
    go.set()
    for t in threads:
        t.join(timeout + 5)
    wall = time.perf_counter() - t0
    kinds: dict[str, list[float]] = {}
    for kind, ms in outcomes:
        kinds.setdefault(kind, []).append(ms)
    return {"requests": n, "answered": len(outcomes), "lost": n - len(outcomes), "wall_s": wall,
            "counts": {k: len(v) for k, v in kinds.items()},
            "median_ms": {k: statistics.median(v) for k, v in kinds.items()},
            "max_ms": {k: max(v) for k, v in kinds.items()}}
