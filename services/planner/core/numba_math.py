"""Scalar arithmetic the compiled kernels share (numba)."""
from __future__ import annotations

import math

from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def wrap_angle(a):
    """``a`` wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi
