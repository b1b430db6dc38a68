"""Where a simulated foot really lands: the planned pose plus a seeded landing error (``simulation/landing/*``).

The error of one landing, in the step's own foot frame: a constant bias ``[dx, dy, dz, dyaw]``, Gaussian noise of
``sigma = [position m (each horizontal axis), yaw rad, height m]``, and with probability ``slip_rate`` a slip of
``slip_distance`` m in a random horizontal direction. All zero (the default) is a perfect robot. The random draws
come from a generator seeded with ``simulation/seed``, so a walk is reproducible.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.model import geometry as geo
from common.model.messages import Foot, Pose
from common.pluginlib.params import ParameterSet


@dataclass(frozen=True)
class LandingNoise:
    """A landing error model; ``land`` applies one draw of it to a planned foot."""

    sigma_position: float = 0.0
    sigma_yaw: float = 0.0
    sigma_height: float = 0.0
    bias: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    slip_rate: float = 0.0
    slip_distance: float = 0.0

    @classmethod
    def from_params(cls, params: ParameterSet) -> LandingNoise:
        """The model of a ParameterSet's ``simulation/landing/*``; ValueError names a bad value."""
        sigma = params.get_floats("simulation/landing/sigma", [0.0, 0.0, 0.0])
        bias = params.get_floats("simulation/landing/bias", [0.0, 0.0, 0.0, 0.0])
        rate = params.get_float("simulation/landing/slip_rate", 0.0)
        dist = params.get_float("simulation/landing/slip_distance", 0.0)
        if len(sigma) != 3 or min(sigma) < 0:
            raise ValueError(f"simulation/landing/sigma must be [position m, yaw rad, height m] >= 0, got {sigma}")
        if len(bias) != 4:
            raise ValueError(f"simulation/landing/bias must be [dx, dy, dz, dyaw], got {bias}")
        if not 0.0 <= rate <= 1.0 or dist < 0:
            raise ValueError("simulation/landing/slip_rate must be within [0, 1] and slip_distance >= 0")
        if not all(math.isfinite(v) for v in (*sigma, *bias, rate, dist)):
            raise ValueError("simulation/landing/* must be finite")
        return cls(sigma[0], sigma[1], sigma[2], (bias[0], bias[1], bias[2], bias[3]), rate, dist)

    @property
    def perfect(self) -> bool:
        """No error at all: every foot lands on its planned pose."""
        return not any((self.sigma_position, self.sigma_yaw, self.sigma_height, *self.bias,
                        self.slip_rate * self.slip_distance))

    def land(self, planned: Foot, rng: np.random.Generator) -> Foot:
        """The foot as it lands when ``planned`` was asked for (one draw from ``rng``; roll and pitch kept)."""
        if self.perfect:
            return planned.copy()
        dx, dy, dz, dyaw = self.bias
        n = rng.standard_normal(4)
        dx += self.sigma_position * n[0]
        dy += self.sigma_position * n[1]
        dz += self.sigma_height * n[2]
        dyaw += self.sigma_yaw * n[3]
        slip, heading = rng.random(2)
        if slip < self.slip_rate:
            dx += self.slip_distance * math.cos(2.0 * math.pi * heading)
            dy += self.slip_distance * math.sin(2.0 * math.pi * heading)
        pose = planned.pose
        yaw = pose.yaw
        c, s = math.cos(yaw), math.sin(yaw)
        position = pose.position + np.array([c * dx - s * dy, s * dx + c * dy, dz])
        orientation = geo.quat_multiply(geo.quat_from_yaw(dyaw), pose.orientation)
        return Foot(planned.leg, Pose(position, geo.normalize_quat(orientation)))


def landing_rng(seed: int) -> np.random.Generator:
    """The generator a simulated controller draws its landing errors from (``simulation/seed``)."""
    return np.random.default_rng(int(seed))
