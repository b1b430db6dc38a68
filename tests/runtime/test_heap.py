"""The C heap's free pages go back to the system: memory that worker threads freed (held by glibc in their arenas,
as the planner's request threads leave it) no longer counts in the process's resident size."""
import subprocess
import sys
import textwrap

import pytest

from common.runtime.heap import HeapTrims, release_free_heap

CHILD = textwrap.dedent("""
    import sys
    import threading

    import numpy as np

    from common.runtime.heap import release_free_heap

    def rss():
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024

    kept = []

    def work():
        blocks = [np.ones(8192) for _ in range(1200)]  # 64 kB each, below the mmap threshold: from the arena
        kept.extend(blocks[::40])  # a few stay alive, so the arena cannot shrink from its top
        del blocks

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    before = rss()
    if sys.argv[1] == "release":
        release_free_heap()
    print(before, rss())
""")


def _rss_after(mode: str) -> tuple[float, float]:
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=120, check=True)
    before, after = (float(v) for v in out.stdout.split())
    return before, after


@pytest.mark.serial
@pytest.mark.skipif(not sys.platform.startswith("linux") or not release_free_heap(), reason="glibc's malloc_trim")
def test_memory_freed_by_threads_leaves_the_resident_size_once_released():
    held_before, held_after = _rss_after("hold")
    before, after = _rss_after("release")
    freed = 4 * 1200 * 64 * 1024 * (1 - 1 / 40) / 2**20  # about 290 MB
    assert held_after > held_before - 0.2 * freed  # without a release glibc keeps it (what the fix is for)
    assert before - after > 0.6 * freed, (before, after)


def test_trims_are_counted_and_timed():
    trims = HeapTrims()
    assert trims.release() == release_free_heap()
    if trims.count:
        assert trims.to_dict()["trims"] == 1 and trims.last_ms >= 0.0
