"""Scalar arithmetic the compiled kernels share (numba)."""
from __future__ import annotations

import math

from numba import njit

from common.model import geometry

TWO_PI = 2.0 * math.pi


#: ``common.model.geometry.wrap_angle``, compiled: one definition for numpy and the kernels.
#: Reference: common.model.geometry:wrap_angle
wrap_angle = njit(cache=True)(geometry.wrap_angle)
