"""The compact terrain update: only changed cells, quantised and compressed (schemas/terrain_update.json).

Layout ("format": "cells/1"): ``tiles`` lists the tiles with changed cells in the update's order; ``mask`` holds
one bit per cell of each tile (tile_size x tile_size, row-major inside the tile, ``np.packbits`` bit order);
the cell arrays hold the changed cells of every tile, tile after tile, each in row-major order:

- height: int16 q, with h = (height_base[tile] + q) * height_step[tile] metres; q = -32768 means unknown.
  Error bound: |h' - h| <= height_step / 2 (0.5 mm with the default 1 mm step).
- normal: int16 (nx, ny) * 32767, nz = sqrt(1 - nx^2 - ny^2) (normals point up); -32768 means unknown.
  Error bound: 1 / 65534 per x/y component.
- sigma: float16 standard deviation of the height (variance = sigma^2); relative error <= 2^-11.
- stamp_offset: float32 seconds after stamp_base; error <= |offset| * 2^-24 (under 6 ms for a day-old cell).

Each array is ``{dtype, shape, data}``; with ``compression: "zstd"`` its data is one zstd frame of the raw
little-endian bytes. An outside client needs only msgpack, numpy, zstandard and the schema (see ``decode``).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import zstandard

FORMAT = "cells/1"
HEIGHT_STEP = 0.001
NORMAL_SCALE = 32767.0
UNKNOWN_Q = -32768
_ZSTD_LEVEL = 1
_CCTX = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)


def _arr(a: np.ndarray, compress: bool) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    raw = a.tobytes()
    d = {"dtype": a.dtype.name, "shape": list(a.shape)}
    if compress:
        d["data"] = _CCTX.compress(raw)
        d["compression"] = "zstd"
    else:
        d["data"] = raw
    return d


def _unarr(d: Any, dtype: str, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Check dtype and shape before decompressing (so a hostile frame cannot inflate past the expected size)."""
    if not isinstance(d, dict) or not {"dtype", "shape", "data"} <= set(d):
        raise ValueError(f"{name} must be an object with dtype, shape and data")
    if str(d["dtype"]) != dtype or [int(s) for s in d["shape"]] != list(shape):
        raise ValueError(f"{name}: expected {dtype} {list(shape)}, got {d['dtype']} {d['shape']}")
    data = d["data"]
    if isinstance(data, str):
        import base64
        data = base64.b64decode(data)
    n = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    comp = d.get("compression")
    if comp == "zstd":
        data = zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=max(n, 1))
    elif comp not in (None, "none"):
        raise ValueError(f"{name}: unknown compression {comp!r}")
    if len(data) != n:
        raise ValueError(f"{name}: {len(data)} bytes, expected {n}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def encode_tiles(m: Any, tiles: list[tuple[int, int]], since_version: int, compress: bool = True) -> dict[str, Any]:
    """The cell arrays of the given tiles' cells changed after since_version (a dict to merge into an update)."""
    from common.terrain import update_kernels as K
    ts = m.tile_size
    tr = np.array([t[0] for t in tiles], np.int64)
    tc = np.array([t[1] for t in tiles], np.int64)
    step = np.full(len(tr), HEIGHT_STEP)
    while True:
        counts, mask, base, q, qn, sigma, st, wide = K.gather(tr, tc, ts, int(since_version), since_version == 0,
                                                             m.height, m.normal, m.variance, m.stamp,
                                                             m.cell_version, step)
        if not wide.any() or step.max() > 1e6:
            break
        step[wide] *= 2.0  # those tiles span more than 65 m at their step: coarsen them (rare: redo the gather)
    keep = counts > 0
    tr, tc, counts, mask, base, step = tr[keep], tc[keep], counts[keep], mask[keep], base[keep], step[keep]
    stamp_base = float(st.min()) if st.size else 0.0
    metas = [{"row": int(r), "col": int(c), "version": int(m.tile_versions[r, c]), "count": int(n)}
             for r, c, n in zip(tr, tc, counts)]
    return {
        "format": FORMAT, "compression": "zstd" if compress else "none", "normal_scale": int(NORMAL_SCALE),
        "unknown": UNKNOWN_Q, "tiles": metas,
        "mask": _arr(mask, compress),
        "height_base": _arr(base.astype(np.int32), compress),
        "height_step": _arr(step.astype(np.float32), compress),
        "height": _arr(q, compress),
        "normal": _arr(qn, compress),
        "sigma": _arr(sigma.astype(np.float16), compress),
        "stamp_base": stamp_base,
        "stamp_offset": _arr((st - stamp_base).astype(np.float32), compress),
    }


def gather_reference(tr: np.ndarray, tc: np.ndarray, ts: int, since: int, only_known: bool, height: np.ndarray,
                     normal: np.ndarray, variance: np.ndarray, stamp: np.ndarray, cell_version: np.ndarray,
                     step: np.ndarray) -> tuple[np.ndarray, ...]:
    """``update_kernels.gather`` in numpy: the cells of tiles (tr, tc) changed after ``since`` (known ones only
    with ``only_known``), quantised as the layout above says: (counts, mask bytes, base, q, qn, sigma, stamps,
    wide: the tiles whose heights span more than int16 steps of their ``step``)."""
    h, w = height.shape
    span = np.arange(ts)
    rows, cols = tr[:, None] * ts + span, tc[:, None] * ts + span  # (T, ts): the tiles' cell indices
    inside = (rows < h)[:, :, None] & (cols < w)[:, None, :]
    rows, cols = np.minimum(rows, h - 1), np.minimum(cols, w - 1)
    mask = inside & (cell_version[rows[:, :, None], cols[:, None, :]] > since)
    if only_known:
        mask &= np.isfinite(height[rows[:, :, None], cols[:, None, :]])
    t, i, j = np.nonzero(mask)  # the changed cells, tile after tile, row-major in each
    rr, cc = rows[t, i], cols[t, j]
    hv = height[rr, cc].astype(np.float64)
    known = np.isfinite(hv)
    steps = np.round(np.where(known, hv, 0.0) / step[t]).astype(np.int64)
    lo, hi = np.full(len(tr), np.iinfo(np.int64).max), np.full(len(tr), np.iinfo(np.int64).min)
    np.minimum.at(lo, t[known], steps[known])
    np.maximum.at(hi, t[known], steps[known])
    none = lo > hi
    lo[none], hi[none] = 0, 0
    base = (lo + hi) // 2
    q = np.where(known, np.clip(steps - base[t], -32767, 32767), UNKNOWN_Q).astype(np.int16)
    nv = normal[rr, cc, :2].astype(np.float64)
    qn = np.where(np.isfinite(nv).all(axis=1)[:, None], np.clip(np.round(nv * NORMAL_SCALE), -32767, 32767),
                  UNKNOWN_Q).astype(np.int16)
    var = variance[rr, cc].astype(np.float64)
    with np.errstate(invalid="ignore"):
        sigma = np.sqrt(np.where(var >= 0, var, np.nan)).astype(np.float32)
    packed = np.packbits(mask.reshape(len(tr), ts * ts), axis=1)
    return mask.sum(axis=(1, 2)), packed, base, q, qn, sigma, stamp[rr, cc], hi - lo > 65534


def cells_reference(mask: np.ndarray, tr: np.ndarray, tc: np.ndarray, ts: int, h: int, w: int,
                    counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``update_kernels.cells`` in numpy: (rows, cols) of the set mask bits, tile after tile, row-major in each;
    empty arrays when a tile's bits disagree with its count or a bit lies outside the (h, w) map."""
    bits = np.unpackbits(mask, axis=1, count=ts * ts).astype(bool)
    t, k = np.nonzero(bits)
    rows, cols = tr[t] * ts + k // ts, tc[t] * ts + k % ts
    if not np.array_equal(bits.sum(axis=1), counts) or (rows >= h).any() or (cols >= w).any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return rows.astype(np.int64), cols.astype(np.int64)


def decode(update: dict[str, Any]) -> dict[str, Any]:
    """The changed cells of an update as arrays: rows, cols, height, normal (N, 3), variance, stamp, and per
    tile (row, col, version). Uses only numpy and zstandard."""
    ts = int(update["tile_size"])
    h, w = (int(v) for v in update["shape"])
    tiles = update.get("tiles") or []
    nt = len(tiles)
    counts = np.array([int(t["count"]) for t in tiles], np.int64)
    tr = np.array([int(t["row"]) for t in tiles], np.int64)
    tc = np.array([int(t["col"]) for t in tiles], np.int64)
    th, tw = -(-h // ts), -(-w // ts)
    if nt and (tr.min() < 0 or tc.min() < 0 or tr.max() >= th or tc.max() >= tw):
        raise ValueError(f"a tile lies outside the {th}x{tw} tile grid")
    n = int(counts.sum())
    nbytes = (ts * ts + 7) // 8
    mask = _unarr(update["mask"], "uint8", (nt, nbytes), "mask")

    base = _unarr(update["height_base"], "int32", (nt,), "height_base").astype(np.float64)
    step = _unarr(update["height_step"], "float32", (nt,), "height_step").astype(np.float64)
    q = _unarr(update["height"], "int16", (n,), "height")
    qn = _unarr(update["normal"], "int16", (n, 2), "normal")
    sigma = _unarr(update["sigma"], "float16", (n,), "sigma").astype(np.float64)
    stamp = _unarr(update["stamp_offset"], "float32", (n,), "stamp_offset").astype(np.float64) \
        + float(update["stamp_base"])
    from common.terrain.update_kernels import cells
    rows, cols = cells(mask, tr, tc, ts, h, w, counts)
    if rows.size != n:
        raise ValueError("a tile's mask disagrees with its count or covers cells outside the map")
    t = np.repeat(np.arange(nt), counts)
    height = np.where(q == UNKNOWN_Q, np.nan, (base[t] + q) * step[t])
    nx, ny = qn[:, 0] * (1.0 / NORMAL_SCALE), qn[:, 1] * (1.0 / NORMAL_SCALE)
    normal = np.empty((n, 3))
    normal[:, 0], normal[:, 1] = nx, ny
    normal[:, 2] = np.sqrt(np.maximum(0.0, 1.0 - nx * nx - ny * ny))
    normal[(qn[:, 0] == UNKNOWN_Q) | (qn[:, 1] == UNKNOWN_Q)] = np.nan
    return {"rows": rows, "cols": cols, "height": height, "normal": normal, "variance": sigma * sigma,
            "stamp": stamp, "tiles": [(int(a["row"]), int(a["col"]), int(a.get("version", update["version"])))
                                      for a in tiles]}
