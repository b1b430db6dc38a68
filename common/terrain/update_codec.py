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


def _gather(a: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(T, ts, ts, ...) cells of a map layer at the tile index grids (T, ts) x (T, ts)."""
    return a[rows[:, :, None], cols[:, None, :]]


def encode_tiles(m: Any, tiles: list[tuple[int, int]], since_version: int, compress: bool = True) -> dict[str, Any]:
    """The cell arrays of the given tiles' cells changed after since_version (a dict to merge into an update)."""
    ts = m.tile_size
    h, w = m.shape
    tr = np.array([t[0] for t in tiles], np.intp)
    tc = np.array([t[1] for t in tiles], np.intp)
    span = np.arange(ts)
    rows, cols = tr[:, None] * ts + span, tc[:, None] * ts + span  # (T, ts): the tiles' cell indices
    inside = (rows < h)[:, :, None] & (cols < w)[:, None, :]
    rows, cols = np.minimum(rows, h - 1), np.minimum(cols, w - 1)
    mask = inside & (_gather(m.cell_version, rows, cols) > since_version)
    height = _gather(m.height, rows, cols)
    if since_version == 0:
        mask &= np.isfinite(height)
    counts = mask.sum(axis=(1, 2))
    keep = counts > 0
    tr, tc, rows, cols, height, mask, counts = (a[keep] for a in (tr, tc, rows, cols, height, mask, counts))
    nt = len(tr)
    t_i, i_i, j_i = np.nonzero(mask)
    rr, cc = rows[t_i, i_i], cols[t_i, j_i]  # the changed cells, tile after tile, row-major in each
    hv = height[mask].astype(np.float64)
    tile_of = np.repeat(np.arange(nt), counts)
    known = np.isfinite(hv)
    step = np.full(nt, HEIGHT_STEP)
    q = np.zeros(hv.size, np.int64)
    base = np.zeros(nt, np.int64)
    if hv.size:
        qk = np.round(np.where(known, hv, 0.0) / HEIGHT_STEP).astype(np.int64)
        lo = np.full(nt, np.iinfo(np.int64).max)
        hi = np.full(nt, np.iinfo(np.int64).min)
        np.minimum.at(lo, tile_of[known], qk[known])
        np.maximum.at(hi, tile_of[known], qk[known])
        lo, hi = np.where(lo > hi, 0, lo), np.where(lo > hi, 0, hi)
        for t in np.flatnonzero(hi - lo > 65534):  # a tile spanning more than 65 m: coarsen its step
            sel = (tile_of == t) & known
            while True:
                step[t] *= 2.0
                qt = np.round(hv[sel] / step[t]).astype(np.int64)
                if qt.max() - qt.min() <= 65534 or step[t] > 1e6:
                    break
            qk[sel], lo[t], hi[t] = qt, qt.min(), qt.max()
        base = (lo + hi) // 2
        q = np.where(known, np.clip(qk - base[tile_of], -32767, 32767), UNKNOWN_Q)
    nv = m.normal[rr, cc].astype(np.float64)
    nknown = np.isfinite(nv[:, 0]) & np.isfinite(nv[:, 1])
    qn = np.full((hv.size, 2), UNKNOWN_Q, np.int64)
    qn[nknown] = np.clip(np.round(nv[nknown, :2] * NORMAL_SCALE), -32767, 32767)
    var = m.variance[rr, cc].astype(np.float64)
    with np.errstate(invalid="ignore"):
        sigma = np.sqrt(np.where(var >= 0, var, np.nan)).astype(np.float16)
    st = m.stamp[rr, cc]
    stamp_base = float(st.min()) if st.size else 0.0
    metas = [{"row": int(r), "col": int(c), "version": int(m.tile_versions[r, c]), "count": int(n)}
             for r, c, n in zip(tr, tc, counts)]
    return {
        "format": FORMAT, "compression": "zstd" if compress else "none", "normal_scale": int(NORMAL_SCALE),
        "unknown": UNKNOWN_Q, "tiles": metas,
        "mask": _arr(np.packbits(mask.reshape(nt, ts * ts), axis=1), compress),
        "height_base": _arr(base.astype(np.int32), compress),
        "height_step": _arr(step.astype(np.float32), compress),
        "height": _arr(q.astype(np.int16), compress),
        "normal": _arr(qn.astype(np.int16), compress),
        "sigma": _arr(sigma, compress),
        "stamp_base": stamp_base,
        "stamp_offset": _arr((st - stamp_base).astype(np.float32), compress),
    }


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
    bits = np.unpackbits(mask, axis=1, count=ts * ts).reshape(nt, ts, ts).astype(bool)
    if not np.array_equal(bits.sum(axis=(1, 2)), counts):
        raise ValueError("a tile's mask and its count disagree")
    base = _unarr(update["height_base"], "int32", (nt,), "height_base").astype(np.float64)
    step = _unarr(update["height_step"], "float32", (nt,), "height_step").astype(np.float64)
    q = _unarr(update["height"], "int16", (n,), "height")
    qn = _unarr(update["normal"], "int16", (n, 2), "normal")
    sigma = _unarr(update["sigma"], "float16", (n,), "sigma").astype(np.float64)
    stamp = _unarr(update["stamp_offset"], "float32", (n,), "stamp_offset").astype(np.float64) \
        + float(update["stamp_base"])
    t, i, j = np.nonzero(bits)
    rows, cols = tr[t] * ts + i, tc[t] * ts + j
    if n and (rows.max() >= h or cols.max() >= w):
        raise ValueError("a mask covers cells outside the map")
    height = np.where(q == UNKNOWN_Q, np.nan, (base[t] + q) * step[t])
    nxy = qn.astype(np.float64) / NORMAL_SCALE
    nz = np.sqrt(np.maximum(0.0, 1.0 - (nxy * nxy).sum(axis=1)))
    normal = np.column_stack([nxy, nz])
    normal[(qn == UNKNOWN_Q).any(axis=1)] = np.nan
    return {"rows": rows, "cols": cols, "height": height, "normal": normal, "variance": sigma * sigma,
            "stamp": stamp, "tiles": [(int(a["row"]), int(a["col"]), int(a.get("version", update["version"])))
                                      for a in tiles]}
