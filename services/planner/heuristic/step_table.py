"""A free-space lower bound on the number of steps to a goal foot, from the robot's own step set.

``StepTable`` holds, for a foot just placed, the fewest steps after which a foot of a given leg can stand
within the goal tolerance of a target pose, as a table over the pose relative to that target (x, y, yaw,
same or other leg). It is computed once per step set by a backward breadth-first search and cached on disk.

Why it is a lower bound (for the planner's steps, on any terrain): every step the planner accepts has its
pose relative to the stance inside the reachability polygon grown by its tolerance, with the yaw change in
the yaw range (``StepSet``). Every foot the planner places has a yaw of its lattice (``bins`` yaw bins), so
the table's yaw axis is those bins, counted from the goal foot's bin, and a step changes it by exactly the
whole bins the yaw range allows (no rounding slack, which would let each step turn up to a bin too far). Its
position axes are cells of ``res`` metres in the frame of the goal foot's bin: cell A links to cell B when
*some* position in A can make *some* step of the continuous set and land in B (offsets grown by the sampling
gap), so the graph has every move the robot has and more, and its distances are never larger than the
robot's. The goal region is the cells within the goal tolerance and the bins ``goal_bins`` (those within the
yaw tolerance of the goal's exact yaw). Paths may leave the table: a cell's value is capped by the steps
needed to leave and come back (``radius``, ``max_reach``), and by the turn still to do.

The closing step is the one step that is not a lattice move: it puts a foot exactly on its goal foot, off the
lattice's cells and yaw bins (a turn of m bins plus the goal yaw's offset from its bin). The last step into the
goal region is therefore counted with the whole-bin turns m such a step may make (``close_bins``, from the
goal feet) and, in a lattice table, offsets grown by half a cell diagonal, so it covers that step too.

A *lattice* table (``TableSpec.lattice``) drops the cell slack, which otherwise adds up over the walk (each step
of a coarse table may gain up to a cell in x and in y): its cells are the planner's own lattice cells, in world
axes, relative to the lattice cell G nearest the goal foot, and a step links two of them exactly when their
integer offset passes the reachability polygon (grown by its tolerance and the polygon raster's sampling) in
the stance's frame; so its moves are the planner's moves. The goal region is the cells within the goal
tolerance plus half a cell diagonal of G (the goal lies that close to G). The lattice is invariant under
quarter turns and under the y mirror, so one table per target yaw bin modulo a quarter turn (``goal_class``)
serves every goal; a foot off the lattice's cells or bins (the start feet) gets no value from it.
"""
from __future__ import annotations

import functools
import hashlib
import io
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.fft import irfft2, next_fast_len, rfft2

from common.model.geometry import wrap_angle
from common.runtime.durable import write_atomic

VERSION = 3
RASTER_SLACK = 0.002  # ReachabilityPolygon tests a raster of 2.5 mm cells: a point up to 1.8 mm out may pass


@dataclass(frozen=True)
class StepSet:
    """The continuous steps a robot may make: (dx, dy) in ``polygon`` grown by ``tolerance`` (relative to the
    stance, swing foot on the +y side), yaw change in [yaw_lo, yaw_hi] (mirrored for the right foot)."""

    polygon: tuple[tuple[float, float], ...]
    tolerance: float
    yaw_lo: float
    yaw_hi: float

    def samples(self, spacing: float) -> tuple[np.ndarray, float]:
        """(K, 2) points of the grown polygon at ``spacing``, and the largest distance from a point of it to a sample."""
        from common.walking.reachability import in_step_polygon
        poly = np.asarray(self.polygon, float)
        lo, hi = poly.min(axis=0) - self.tolerance - spacing, poly.max(axis=0) + self.tolerance + spacing
        gx = np.arange(lo[0], hi[0] + spacing, spacing)
        gy = np.arange(lo[1], hi[1] + spacing, spacing)
        px, py = (a.ravel() for a in np.meshgrid(gx, gy, indexing="ij"))
        grown = in_step_polygon(px, py, poly, self.tolerance + spacing)
        return np.column_stack([px[grown], py[grown]]), spacing * math.sqrt(0.5)

    @property
    def max_reach(self) -> float:
        """Largest distance from the stance to the swing foot (the polygon raster's sampling included)."""
        poly = np.asarray(self.polygon, float)
        return float(np.hypot(poly[:, 0], poly[:, 1]).max()) + self.tolerance + RASTER_SLACK

    @property
    def max_turn(self) -> float:
        """Largest yaw change of a placed foot relative to its stance."""
        return max(abs(self.yaw_lo), abs(self.yaw_hi))

    @property
    def pair_reach(self) -> float:
        """Largest distance one foot moves over two consecutive steps (the other foot's, then its own).

        The move is o1 + R(d1) o2, o1 in the mirrored polygon, o2 in the polygon, d1 the other foot's turn: its
        length is convex in o1 and o2, so the largest is at polygon vertices (each grown by the tolerance)."""
        return _pair_reach(self)

    @property
    def pair_turn(self) -> float:
        """Largest yaw change of one foot over two consecutive steps (its mirrored range plus its own)."""
        return self.yaw_hi - self.yaw_lo


@functools.lru_cache(maxsize=16)
def _pair_reach(steps: StepSet) -> float:
    """``StepSet.pair_reach``, computed once per step set (every request builds its step set anew)."""
    poly = np.asarray(steps.polygon, float)
    d1 = np.linspace(-steps.yaw_hi, -steps.yaw_lo, 721)
    c, s = np.cos(d1)[:, None, None], np.sin(d1)[:, None, None]
    o1x, o1y = poly[None, :, None, 0], -poly[None, :, None, 1]
    o2x, o2y = poly[None, None, :, 0], poly[None, None, :, 1]
    r = np.hypot(o1x + c * o2x - s * o2y, o1y + s * o2x + c * o2y).max()
    gap = float(np.hypot(poly[:, 0], poly[:, 1]).max()) * (d1[1] - d1[0])
    return float(r) + 2.0 * (steps.tolerance + RASTER_SLACK) + gap


@dataclass(frozen=True)
class TableSpec:
    """What determines a table (its cache key)."""

    steps: StepSet
    tol_xy: float
    tol_yaw: float
    res: float = 0.04
    bins: int = 32
    radius: float = 2.0
    goal_bins: tuple[int, int] = (0, 0)
    lattice: bool = False
    goal_class: int = 0
    close_bins: tuple[int, int] | None = None

    @property
    def goal_tol(self) -> float:
        """Radius of the goal region around the table's origin (a lattice table's origin is G, near the goal)."""
        return self.tol_xy + (self.res * math.sqrt(0.5) if self.lattice else 0.0)

    def key(self) -> str:
        blob = json.dumps({"v": VERSION, **asdict(self)}, sort_keys=True, default=list)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _offsets(spec: TableSpec, k: int, sign: float, grow: float = 0.0) -> np.ndarray:
    """(M, 2) integer cell offsets a foot of yaw bin ``k`` may land at (swing on the ``sign`` side), each step
    grown by ``grow`` metres."""
    if spec.lattice:
        return _lattice_offsets(spec, k, sign, grow)
    res, b = spec.res, 2 * math.pi / spec.bins
    pts, gap = _samples(spec.steps)
    ths = np.array([k * b])
    gap += 1e-6 + grow
    dx, dy = pts[:, 0], sign * pts[:, 1]
    c, s = np.cos(ths)[:, None], np.sin(ths)[:, None]
    qx, qy = (c * dx - s * dy).ravel(), (s * dx + c * dy).ravel()
    lo_i, hi_i = np.ceil((qx - res - gap) / res).astype(np.int64), np.floor((qx + res + gap) / res).astype(np.int64)
    lo_j, hi_j = np.ceil((qy - res - gap) / res).astype(np.int64), np.floor((qy + res + gap) / res).astype(np.int64)
    span_i, span_j = int((hi_i - lo_i).max()) + 1, int((hi_j - lo_j).max()) + 1
    off, m = 1 << 12, 1 << 13
    found = []
    for a in range(span_i):
        for b in range(span_j):
            ok = (lo_i + a <= hi_i) & (lo_j + b <= hi_j)
            found.append((lo_i[ok] + a + off) * m + (lo_j[ok] + b + off))
    code = np.unique(np.concatenate(found))
    return np.column_stack([code // m - off, code % m - off])


def _lattice_offsets(spec: TableSpec, k: int, sign: float, grow: float) -> np.ndarray:
    """(M, 2) integer lattice offsets whose step, in the frame of a stance of yaw bin ``k``, passes the polygon."""
    from common.walking.reachability import in_step_polygon
    res, b = spec.res, 2 * math.pi / spec.bins
    r = int(math.ceil((spec.steps.max_reach + grow) / res)) + 1
    ii, jj = (a.ravel() for a in np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"))
    c, s = math.cos(k * b), math.sin(k * b)
    dx, dy = ii * res, jj * res
    u, v = c * dx + s * dy, -s * dx + c * dy
    ok = in_step_polygon(u, sign * v, np.asarray(spec.steps.polygon, float), spec.steps.tolerance + RASTER_SLACK + grow)
    return np.column_stack([ii[ok], jj[ok]])


_SAMPLES: dict[StepSet, tuple[np.ndarray, float]] = {}


def _samples(steps: StepSet) -> tuple[np.ndarray, float]:
    if steps not in _SAMPLES:
        _SAMPLES.clear()
        _SAMPLES[steps] = steps.samples(0.005)
    return _SAMPLES[steps]


def _yaw_offsets(spec: TableSpec, sign: float) -> list[int]:
    """Whole yaw bins a step may turn the placed foot by (the lattice's yaws differ by whole bins)."""
    b = 2 * math.pi / spec.bins
    lo, hi = (spec.steps.yaw_lo, spec.steps.yaw_hi) if sign > 0 else (-spec.steps.yaw_hi, -spec.steps.yaw_lo)
    return [d for d in range(-spec.bins, spec.bins + 1) if lo - 1e-9 <= d * b <= hi + 1e-9]


def compute(spec: TableSpec) -> np.ndarray:
    """(2, N, N, bins) uint8 step counts: [0] the current foot is the target's leg, [1] the other leg.

    The target is a left foot at the origin (a lattice table: G) facing bin ``goal_class`` (a coarse table: +x,
    in the goal bin's frame); a right target is looked up mirrored."""
    res, bins = spec.res, spec.bins
    half = int(math.ceil(spec.radius / res))
    n = 2 * half + 1
    idx = (np.arange(n) - half) * res
    gx, gy = np.meshgrid(idx, idx, indexing="ij")
    if spec.lattice:
        near_xy = np.hypot(gx, gy) <= spec.goal_tol + 1e-9
    else:
        # cells touching the goal region: distance from the cell box to the origin <= tol
        bx = np.maximum(np.abs(gx) - res / 2, 0.0)
        by = np.maximum(np.abs(gy) - res / 2, 0.0)
        near_xy = np.hypot(bx, by) <= spec.tol_xy
    k_rel = (np.arange(bins) - spec.goal_class + bins // 2) % bins - bins // 2
    near_th = (k_rel >= spec.goal_bins[0]) & (k_rel <= spec.goal_bins[1])
    reached = np.zeros((2, n, n, bins), bool)
    reached[0] = near_xy[:, :, None] & near_th[None, None, :]
    dist = np.full((2, n, n, bins), 255, np.uint8)
    dist[reached] = 0
    # leg layer L: the current foot is the target's leg (0, a left foot) or not (1, a right foot); its next
    # step is made by the other leg, so from layer L it lands in layer 1 - L. The step into the goal region
    # (the first of this backward search) may be the closing step: offsets grown by G's distance to the goal,
    # and the whole-bin turns ``close_bins`` that land on the goal bin when the goal yaw lies off it
    grow = res * math.sqrt(0.5) if spec.lattice else 0.0
    kernels, yaw_sets, offs = {}, {}, {}
    for first in (False, True):
        for layer in (0, 1):
            sign = -1.0 if layer == 0 else 1.0  # a left stance swings the right foot (on its -y side)
            yaw_sets[first, layer] = _yaw_offsets(spec, sign)
            if first and layer == 1 and spec.close_bins is not None:
                yaw_sets[first, layer] = sorted(set(yaw_sets[first, layer]) | set(range(spec.close_bins[0],
                                                                                        spec.close_bins[1] + 1)))
            for k in range(bins):
                offs[first, layer, k] = _offsets(spec, k, sign, grow if first else 0.0)
    reach_cells = max(int(np.abs(o).max()) for o in offs.values())
    size = next_fast_len(n + 2 * reach_cells + 1, real=True)
    for key, off in offs.items():
        ker = np.zeros((size, size))
        ker[(-off[:, 0]) % size, (-off[:, 1]) % size] = 1.0  # correlation: A reached if A + o reached
        kernels[key] = rfft2(ker)
    max_steps = 250
    for step_n in range(1, max_steps):
        first = step_n == 1
        new = np.zeros_like(reached)
        for layer in (0, 1):
            src = reached[1 - layer]
            for k in range(bins):
                acc = np.zeros((n, n), bool)
                for d in yaw_sets[first, layer]:
                    acc |= src[:, :, (k + d) % bins]
                if not acc.any():
                    continue
                pad = np.zeros((size, size))
                pad[:n, :n] = acc
                conv = irfft2(rfft2(pad) * kernels[first, layer, k], s=(size, size))[:n, :n]
                new[layer, :, :, k] = conv > 0.5
        fresh = new & ~reached
        if not fresh.any():
            break
        dist[fresh] = step_n
        reached |= fresh
    return dist


def lattice_class(gyaw: float, bins: int, mirror: bool) -> tuple[int, int]:
    """(goal_class, quarter turns q) of a target's yaw bin (negated when mirrored): bin = goal_class + q * bins / 4."""
    b = 2 * math.pi / bins
    kg = int(np.rint(gyaw / b))
    kg = -kg if mirror else kg
    if bins % 4:
        return kg % bins, 0
    quarter = bins // 4
    return kg % quarter, (kg // quarter) % 4


#: The kind of the shared cache the step tables live in (``common.runtime.state.cache_dir``).
CACHE_KIND = "step_tables"


def default_cache_dir() -> Path:
    """Where step tables are kept: the shared, content-keyed cache (``$FOOTSTEP_CACHE_DIR/step_tables``, else
    the user cache dir), whatever the state directory and namespace; setup builds the shipped robots' tables."""
    from common.runtime.state import cache_dir
    return cache_dir(CACHE_KIND)


def adopt_tables(source: Path, cache: Path) -> int:
    """Copy the tables in ``source`` (the state directory they were kept in before) that ``cache`` lacks; they are
    named by their content key, so a copy is the same table. Returns how many were copied."""
    if not source.is_dir() or source.resolve() == cache.resolve():
        return 0
    n = 0
    for p in sorted(source.glob("step_table-*.npy")):
        if not (cache / p.name).exists():
            write_atomic(cache / p.name, p.read_bytes())
            n += 1
    return n


class StepTable:
    """Lookup of the step lower bound, with the leave-and-return and turning caps applied."""

    def __init__(self, spec: TableSpec, counts: np.ndarray):
        self.spec = spec
        self.half = (counts.shape[1] - 1) // 2
        self.counts = counts
        self.flat = np.ascontiguousarray(counts.ravel(), np.uint8)
        self.reach = spec.steps.max_reach
        self.turn = spec.steps.max_turn
        self.bin = 2 * math.pi / spec.bins
        self.edge = spec.radius - spec.res
        self.back = math.ceil(max(self.edge - spec.goal_tol, 0.0) / self.reach - 1e-9)

    @classmethod
    def load_or_compute(cls, spec: TableSpec, cache_dir: Path | None, compute_missing: bool = True) -> StepTable | None:
        """From ``cache_dir/step_table-<key>.npy`` if there, else computed and written there (atomically); None
        when it is not there and not ``compute_missing``."""
        path = cache_dir / f"step_table-{spec.key()}.npy" if cache_dir is not None else None
        if path is not None and path.exists():
            try:
                counts = np.load(path, allow_pickle=False)
                if counts.ndim == 4 and counts.shape[0] == 2 and counts.shape[3] == spec.bins:
                    return cls(spec, counts)
            except (OSError, ValueError):
                pass
        if not compute_missing:
            return None
        counts = compute(spec)
        if path is not None:
            buf = io.BytesIO()
            np.save(buf, counts, allow_pickle=False)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(path, buf.getvalue())
            except OSError:
                pass
        return cls(spec, counts)

    def steps_to(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, same_leg: bool | np.ndarray) -> np.ndarray:
        """Fewest steps until a foot of the target's leg stands on the target, for current feet at (x, y, yaw)
        in the frame of the target's yaw bin (target a left foot; mirror y and yaw for a right one); ``same_leg``
        per foot. A yaw off the lattice's bins gets the distance and turn floor only."""
        sp = self.spec
        dist = np.hypot(x, y)
        dyaw = wrap_angle(yaw)
        floor = np.ceil(np.maximum(np.maximum(dist - sp.tol_xy, 0.0) / self.reach,
                                   (np.abs(dyaw) - sp.tol_yaw - self.bin / 2) / self.turn) - 1e-9)
        n = self.counts.shape[1]
        i = np.rint(x * (1.0 / sp.res)).astype(np.int64) + self.half
        j = np.rint(y * (1.0 / sp.res)).astype(np.int64) + self.half
        kf = dyaw * (sp.bins / (2 * math.pi))
        k = np.rint(kf).astype(np.int64) % sp.bins
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n) & (np.abs(kf - np.rint(kf)) < 1e-3)
        layer = np.where(same_leg, 0, 1)
        flat = ((layer * n + np.where(inside, i, 0)) * n + np.where(inside, j, 0)) * sp.bins + k
        val = self.flat[flat]
        # a path that leaves the table: out to its edge and back again
        leave = np.ceil(np.maximum(self.edge - dist, 0.0) / self.reach - 1e-9) + self.back
        return np.where(inside, np.maximum(np.minimum(val, np.maximum(leave, floor)), floor), floor)

    def lattice_steps(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, gx: float, gy: float, q: int,
                      mirror: bool, same_leg: bool, floor: np.ndarray) -> np.ndarray:
        """A lattice table's steps for feet at world (x, y, yaw) towards a target at (gx, gy) whose yaw bin is q
        quarter turns from ``goal_class`` (``lattice_class``; ``floor``: the caller's distance and turn floor);
        0 where it says nothing (off the lattice's cells or bins, outside the table)."""
        sp = self.spec
        gi, gj = int(np.rint(gx / sp.res)), int(np.rint(gy / sp.res))
        fi, fj, kf = x / sp.res, y / sp.res, yaw / self.bin
        ci, cj, ck = np.rint(fi), np.rint(fj), np.rint(kf)
        on = (np.abs(fi - ci) <= 1e-6) & (np.abs(fj - cj) <= 1e-6) & (np.abs(kf - ck) <= 1e-3)
        di, dj, k = ci.astype(np.int64) - gi, cj.astype(np.int64) - gj, ck.astype(np.int64)
        if mirror:
            dj, k = -dj, -k
        for _ in range(q):  # a quarter turn back: (i, j) -> (j, -i)
            di, dj = dj, -di
        k = (k - q * (sp.bins // 4)) % sp.bins
        n = self.counts.shape[1]
        i, j = di + self.half, dj + self.half
        inside = on & (i >= 0) & (i < n) & (j >= 0) & (j < n)
        layer = 0 if same_leg else 1
        flat = ((layer * n + np.where(inside, i, 0)) * n + np.where(inside, j, 0)) * sp.bins + k
        val = self.flat[flat].astype(np.float64)
        leave = np.ceil(np.maximum(self.edge - np.hypot(di, dj) * sp.res, 0.0) / self.reach - 1e-9) + self.back
        return np.where(inside, np.maximum(np.minimum(val, np.maximum(leave, floor)), floor), 0.0)
