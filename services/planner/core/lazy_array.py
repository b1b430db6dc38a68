"""Zero-filled arrays for large, sparsely touched search regions, paged in 4 KiB at a time.

numpy asks the kernel for transparent huge pages on every large array; a search touches a few thousand
scattered states of a region with tens of millions, and the first touch of each 2 MiB huge page then zeroes
(and may first compact) 2 MiB. Measured: 20,000 scattered writes into six 25M-element arrays took 1.7 s with
huge pages and 0.13 s without (`benchmarks/lazy_array.py`).
"""
from __future__ import annotations

import mmap

import numpy as np

#: Arrays smaller than this come from np.zeros (huge pages do not matter there).
SMALL = 1 << 22


def lazy_zeros(shape: int | tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
    """A zeroed array backed by an anonymous mapping without huge pages (only touched pages cost memory)."""
    dt = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    count = int(np.prod(shape, dtype=np.int64))
    nbytes = count * dt.itemsize
    if nbytes < SMALL:
        return np.zeros(shape, dt)
    buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        buf.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buf, dt, count).reshape(shape)
