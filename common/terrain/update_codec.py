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
_ZSTD_LEVEL = 3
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
    ts = m.tile_size
    h, w = m.shape
    masks, metas, rows, cols = [], [], [], []
    for row, col in tiles:
        rs, cs = m.tile_slices(row, col)
        sub = m.cell_version[rs, cs] > since_version
        if since_version == 0:
            sub &= np.isfinite(m.height[rs, cs])
        if not sub.any():
            continue
        full = np.zeros((ts, ts), bool)
        full[:sub.shape[0], :sub.shape[1]] = sub
        masks.append(np.packbits(full.reshape(-1)))
        r, c = np.nonzero(sub)
        rows.append(r + rs.start)
        cols.append(c + cs.start)
        metas.append({"row": int(row), "col": int(col), "version": int(m.tile_versions[row, col]),
                      "count": int(r.size)})
    nt = len(metas)
    rr = np.concatenate(rows) if rows else np.zeros(0, np.intp)
    cc = np.concatenate(cols) if cols else np.zeros(0, np.intp)
    counts = np.array([t["count"] for t in metas], np.int64)
    hv = m.height[rr, cc].astype(np.float64)
    known = np.isfinite(hv)
    step = np.full(nt, HEIGHT_STEP, np.float64)
    qabs = np.zeros(rr.size, np.int64)
    base = np.zeros(nt, np.int64)
    if rr.size:
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        for t in range(nt):  # per tile: coarsen the step until the tile's height range fits in int16
            sl = slice(starts[t], starts[t] + counts[t])
            kv = hv[sl][known[sl]]
            while True:
                q = np.round(kv / step[t]).astype(np.int64)
                lo, hi = (int(q.min()), int(q.max())) if q.size else (0, 0)
                if hi - lo <= 65534 or step[t] > 1e6:
                    break
                step[t] *= 2.0
            base[t] = (lo + hi) // 2 if hi - lo <= 65534 else lo
            qk = np.clip(q - base[t], -32767, 32767)
            block = np.full(counts[t], UNKNOWN_Q, np.int64)
            block[known[sl]] = qk
            qabs[sl] = block
    nv = m.normal[rr, cc].astype(np.float64)
    nknown = np.isfinite(nv[:, 0]) & np.isfinite(nv[:, 1])
    qn = np.full((rr.size, 2), UNKNOWN_Q, np.int64)
    qn[nknown] = np.clip(np.round(nv[nknown, :2] * NORMAL_SCALE), -32767, 32767)
    var = m.variance[rr, cc].astype(np.float64)
    with np.errstate(invalid="ignore"):
        sigma = np.sqrt(np.where(var >= 0, var, np.nan)).astype(np.float16)
    st = m.stamp[rr, cc]
    stamp_base = float(st.min()) if st.size else 0.0
    return {
        "format": FORMAT, "compression": "zstd" if compress else "none", "normal_scale": int(NORMAL_SCALE),
        "unknown": UNKNOWN_Q, "tiles": metas,
        "mask": _arr(np.stack(masks) if masks else np.zeros((0, ts * ts // 8 + (ts * ts % 8 > 0)), np.uint8),
                     compress),
        "height_base": _arr(base.astype(np.int32), compress),
        "height_step": _arr(step.astype(np.float32), compress),
        "height": _arr(qabs.astype(np.int16), compress),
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
    n = int(counts.sum())
    nbytes = (ts * ts + 7) // 8
    mask = _unarr(update["mask"], "uint8", (nt, nbytes), "mask")
    base = _unarr(update["height_base"], "int32", (nt,), "height_base").astype(np.float64)
    step = _unarr(update["height_step"], "float32", (nt,), "height_step").astype(np.float64)
    q = _unarr(update["height"], "int16", (n,), "height")
    qn = _unarr(update["normal"], "int16", (n, 2), "normal")
    sigma = _unarr(update["sigma"], "float16", (n,), "sigma").astype(np.float64)
    stamp = _unarr(update["stamp_offset"], "float32", (n,), "stamp_offset").astype(np.float64) + float(update["stamp_base"])
    rows, cols = np.empty(n, np.int64), np.empty(n, np.int64)
    at = 0
    th, tw = -(-h // ts), -(-w // ts)
    for t, meta in enumerate(tiles):
        tr, tc = int(meta["row"]), int(meta["col"])
        if not (0 <= tr < th and 0 <= tc < tw):
            raise ValueError(f"tile ({tr}, {tc}) outside the {th}x{tw} tile grid")
        bits = np.unpackbits(mask[t])[:ts * ts].reshape(ts, ts)
        r, c = np.nonzero(bits)
        if r.size != counts[t]:
            raise ValueError(f"tile ({tr}, {tc}): mask has {r.size} cells, count says {counts[t]}")
        r, c = r + tr * ts, c + tc * ts
        if r.size and (r.max() >= h or c.max() >= w):
            raise ValueError(f"tile ({tr}, {tc}): mask covers cells outside the map")
        rows[at:at + r.size], cols[at:at + r.size] = r, c
        at += r.size
    tile_of = np.repeat(np.arange(nt), counts)
    height = np.where(q == UNKNOWN_Q, np.nan, (base[tile_of] + q) * step[tile_of])
    nxy = qn.astype(np.float64) / NORMAL_SCALE
    nz = np.sqrt(np.maximum(0.0, 1.0 - (nxy * nxy).sum(axis=1)))
    normal = np.column_stack([nxy, nz])
    normal[(qn == UNKNOWN_Q).any(axis=1)] = np.nan
    return {"rows": rows, "cols": cols, "height": height, "normal": normal, "variance": sigma * sigma,
            "stamp": stamp, "tiles": [(int(t["row"]), int(t["col"]), int(t.get("version", update["version"])))
                                      for t in tiles]}
