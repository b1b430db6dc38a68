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



def _mapping(a: np.ndarray) -> tuple[mmap.mmap, int] | None:
    """(the anonymous mapping behind a ``lazy_zeros`` array or a view of it, the array's byte offset in it)."""
    root, x = a, a.base
    while isinstance(x, np.ndarray):
        root, x = x, x.base
    if isinstance(x, memoryview):
        x = x.obj
    if not isinstance(x, mmap.mmap):
        return None
    return x, a.__array_interface__["data"][0] - root.__array_interface__["data"][0]



def release(a: np.ndarray, spans: list[tuple[int, int]]) -> None:
    """Hand back to the system the whole pages of a ``lazy_zeros`` array's leading-axis entries [start, stop) of each
    span: they read zero again and cost memory again only once written (entries on a page only partly in a span,
    and a plain array, keep their values)."""
    found = _mapping(a) if a.flags.c_contiguous else None
    if found is None:
        return
    buf, offset = found
    row, page = a.strides[0], mmap.PAGESIZE
    for start, stop in spans:
        lo = -(-(offset + max(int(start), 0) * row) // page) * page
        hi = (offset + min(int(stop), a.shape[0]) * row) // page * page
        if hi > lo:
            buf.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
