"""Foot poses, batches of candidate steps and the lattice that gives every search state an integer key.

A search state is one foot that has just been placed: (x cell, y cell, yaw bin, leg). Its z, roll and pitch
come from the terrain at that cell and yaw, so they are the same however the state was reached. Keys are
dense integers over a bounded region, so the search can keep g-values in flat arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from common.model.geometry import wrap_angle
from services.planner.core.lattice_kernels import snap_unique

LEFT, RIGHT = 0, 1
LEG_NAMES = ("left", "right")


def leg_index(name: str) -> int:
    """0 for 'left', 1 for 'right'."""
    return LEG_NAMES.index(name)


def other(leg: int) -> int:
    return 1 - leg


def clamp(a: np.ndarray, lo, hi) -> np.ndarray:
    """np.clip without its per-call overhead (it runs several times per expansion)."""
    return np.minimum(np.maximum(a, lo), hi)


@dataclass
class FootPose:
    """One placed foot (scalar)."""

    leg: int
    x: float
    y: float
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    support: float = 1.0


@dataclass
class StepBatch:
    """N candidate steps sharing one stance foot: the ``leg`` swings from ``before`` to each candidate.

    ``dx, dy, dyaw`` are the candidate relative to the stance foot, mirrored so the swing foot is always on
    the +y side (the reachability polygon's frame); ``dz`` is candidate z minus stance z.
    """

    leg: int
    stance: FootPose
    before: FootPose
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    z: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    support: np.ndarray
    unknown: np.ndarray
    intrusion: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dyaw: np.ndarray
    dz: np.ndarray
    cost: np.ndarray
    risk: np.ndarray
    swing_height: np.ndarray
    step_duration: np.ndarray
    key: np.ndarray

    _ARRAYS = ("x", "y", "yaw", "z", "roll", "pitch", "support", "unknown", "intrusion", "dx", "dy", "dyaw",
               "dz", "cost", "risk", "swing_height", "step_duration", "key")

    def __len__(self) -> int:
        return len(self.x)

    @classmethod
    def build(cls, leg: int, stance: FootPose, before: FootPose, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
              z: np.ndarray, roll: np.ndarray, pitch: np.ndarray, support: np.ndarray | None = None,
              unknown: np.ndarray | None = None, intrusion: np.ndarray | None = None,
              key: np.ndarray | None = None) -> StepBatch:
        """A batch with the relative pose computed and cost, risk, swing and duration zeroed."""
        n = len(x)
        c, s = math.cos(stance.yaw), math.sin(stance.yaw)
        ox, oy = x - stance.x, y - stance.y
        sign = 1.0 if leg == LEFT else -1.0
        zeros = np.zeros(n)
        return cls(leg=leg, stance=stance, before=before, x=x, y=y, yaw=yaw, z=z, roll=roll, pitch=pitch,
                   support=np.ones(n) if support is None else support,
                   unknown=zeros.copy() if unknown is None else unknown,
                   intrusion=np.full(n, -1.0) if intrusion is None else intrusion,
                   dx=c * ox + s * oy, dy=sign * (-s * ox + c * oy), dyaw=sign * wrap_angle(yaw - stance.yaw),
                   dz=z - stance.z, cost=zeros.copy(), risk=zeros.copy(), swing_height=zeros.copy(),
                   step_duration=zeros.copy(), key=np.full(n, -1, np.int64) if key is None else key)

    def subset(self, mask: np.ndarray) -> StepBatch:
        """The candidates where ``mask`` is true (or at the given indices)."""
        return replace(self, **{f: getattr(self, f)[mask] for f in self._ARRAYS})

    def foot(self, i: int) -> FootPose:
        return FootPose(self.leg, float(self.x[i]), float(self.y[i]), float(self.z[i]), float(self.roll[i]),
                        float(self.pitch[i]), float(self.yaw[i]), float(self.support[i]))


@dataclass
class Lattice:
    """The discrete state space: cells of ``cell`` metres over a bounded region, ``bins`` yaw bins, two legs."""

    cell: float
    bins: int
    ix0: int
    iy0: int
    width: int
    height: int

    @classmethod
    def covering(cls, cell: float, bins: int, x_range: tuple[float, float], y_range: tuple[float, float]) -> Lattice:
        ix0 = int(math.floor(x_range[0] / cell))
        iy0 = int(math.floor(y_range[0] / cell))
        return cls(cell, bins, ix0, iy0, int(math.ceil(x_range[1] / cell)) - ix0 + 1,
                   int(math.ceil(y_range[1] / cell)) - iy0 + 1)

    @property
    def bin_size(self) -> float:
        return 2.0 * math.pi / self.bins

    @property
    def cells_per_leg(self) -> int:
        return self.bins * self.width * self.height

    @property
    def size(self) -> int:
        """Number of states (the virtual goal state gets key ``size``)."""
        return 2 * self.cells_per_leg

    def snap(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray):
        """Cell and bin indices of continuous poses, and whether they lie inside the region."""
        ix = np.rint(np.asarray(x) / self.cell).astype(np.int64) - self.ix0
        iy = np.rint(np.asarray(y) / self.cell).astype(np.int64) - self.iy0
        ib = np.rint(np.asarray(yaw) / self.bin_size).astype(np.int64) % self.bins
        inside = (ix >= 0) & (ix < self.width) & (iy >= 0) & (iy < self.height)
        return ix, iy, ib, inside

    def snap_unique(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray):
        """(cell keys ascending, x, y, yaw) of the distinct cells that poses inside the region snap to (compiled:
        ``snap``, ``cell_key``, ``np.unique`` and ``positions`` in one pass)."""
        return snap_unique(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(y, np.float64),
                           np.ascontiguousarray(yaw, np.float64), float(self.cell), float(self.bin_size),
                           int(self.bins), int(self.ix0), int(self.iy0), int(self.width), int(self.height))

    def snap_unique_reference(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray):
        """``snap_unique`` in numpy (``snap``, ``cell_key``, ``np.unique`` and ``positions``): the specification
        its compiled kernel is tested against."""
        ix, iy, ib, inside = self.snap(x, y, yaw)
        ix, iy, ib = ix[inside], iy[inside], ib[inside]
        ck, first = np.unique(self.cell_key(ix, iy, ib), return_index=True)
        return (ck, *self.positions(ix[first], iy[first], ib[first]))

    def cell_key(self, ix: np.ndarray, iy: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """Key of a (cell, yaw bin) irrespective of leg: the placement cache's index (yaw bins of a cell adjacent,
        so the lazily paged arrays touch few pages)."""
        return (iy * self.width + ix) * self.bins + ib

    def key(self, ix: np.ndarray, iy: np.ndarray, ib: np.ndarray, leg: int | np.ndarray) -> np.ndarray:
        return np.asarray(leg, np.int64) * self.cells_per_leg + self.cell_key(ix, iy, ib)

    def coarse_key(self, key: int, factor: int) -> int:
        """The coarse cell of a state key: its leg and yaw bin in the ``factor`` x ``factor`` block of cells
        holding its cell (``factor`` 1: the state itself). Compiled: ``search/fused_kernel.coarse_key``."""
        leg, ck = divmod(int(key), self.cells_per_leg)
        rest, ib = divmod(ck, self.bins)
        iy, ix = divmod(rest, self.width)
        cw, ch = -(-self.width // factor), -(-self.height // factor)
        return ((leg * ch + iy // factor) * cw + ix // factor) * self.bins + ib

    def coarse_size(self, factor: int) -> int:
        """Number of coarse cells (``coarse_key``) of both legs."""
        return 2 * -(-self.width // factor) * -(-self.height // factor) * self.bins

    def decode(self, key: int) -> tuple[int, float, float, float, int]:
        """(leg, x, y, yaw, cell key) of a state key, yaw wrapped to [-pi, pi)."""
        leg, ck = divmod(int(key), self.cells_per_leg)
        rest, ib = divmod(ck, self.bins)
        iy, ix = divmod(rest, self.width)
        yaw = float(wrap_angle(ib * self.bin_size))
        return leg, (ix + self.ix0) * self.cell, (iy + self.iy0) * self.cell, yaw, ck

    def positions(self, ix: np.ndarray, iy: np.ndarray, ib: np.ndarray):
        """Continuous x, y, yaw of lattice indices."""
        return ((ix + self.ix0) * self.cell, (iy + self.iy0) * self.cell, wrap_angle(ib * self.bin_size))

