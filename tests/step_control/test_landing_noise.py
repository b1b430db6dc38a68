"""The simulated landing error: the planned pose plus a bias in the foot's own frame, seeded Gaussian noise and
slips; all zero is a perfect robot."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common.model.messages import Foot, Pose
from common.pluginlib.params import ParameterSet
from services.step_control.landing_noise import LandingNoise, landing_rng


def _foot(yaw: float = 0.0) -> Foot:
    return Foot("left", Pose.from_xyz_rpy(1.0, 0.11, 0.05, yaw=yaw))


def _landing(**landing) -> LandingNoise:
    return LandingNoise.from_params(ParameterSet("t", {"simulation": {"landing": landing}}))


def test_all_zero_is_a_perfect_robot():
    noise = LandingNoise.from_params(ParameterSet("t", {}))
    assert noise.perfect
    got = noise.land(_foot(0.3), landing_rng(1))
    assert np.array_equal(got.pose.position, _foot(0.3).pose.position)
    assert got.pose.yaw == pytest.approx(0.3)


def test_the_bias_is_in_the_step_s_own_foot_frame():
    noise = _landing(bias=[0.0, 0.01, 0.002, 0.05])
    facing_y = noise.land(_foot(math.pi / 2), landing_rng(0))
    # the foot faces +y, so its own left (+y in the foot frame) is world -x
    assert facing_y.pose.x == pytest.approx(1.0 - 0.01)
    assert facing_y.pose.y == pytest.approx(0.11)
    assert facing_y.pose.z == pytest.approx(0.052)
    assert facing_y.pose.yaw == pytest.approx(math.pi / 2 + 0.05)
    assert facing_y.leg == "left"


def test_the_same_seed_lands_the_same_way_and_sigma_sets_the_spread():
    noise = _landing(sigma=[0.02, 0.05, 0.01])
    a = [noise.land(_foot(), landing_rng(7)).pose.position for _ in range(3)]
    rng1, rng2 = landing_rng(7), landing_rng(7)
    run1 = np.array([noise.land(_foot(), rng1).pose.position for _ in range(2000)])
    run2 = np.array([noise.land(_foot(), rng2).pose.position for _ in range(2000)])
    assert np.array_equal(run1, run2)
    assert np.array_equal(a[0], a[1])  # a fresh generator of one seed draws the same first landing
    other = np.array([noise.land(_foot(), landing_rng(8)).pose.position for _ in range(5)])
    assert not np.array_equal(other, run1[:5])
    err = run1 - _foot().pose.position
    assert np.std(err[:, 0]) == pytest.approx(0.02, rel=0.1)
    assert np.std(err[:, 1]) == pytest.approx(0.02, rel=0.1)
    assert np.std(err[:, 2]) == pytest.approx(0.01, rel=0.1)
    assert abs(np.mean(err[:, 0])) < 0.002


def test_a_share_of_the_steps_slips_the_slip_distance():
    noise = _landing(slip_rate=0.25, slip_distance=0.07)
    rng = landing_rng(3)
    off = np.array([np.linalg.norm(noise.land(_foot(), rng).pose.position - _foot().pose.position)
                    for _ in range(2000)])
    slipped = off > 1e-9
    assert slipped.mean() == pytest.approx(0.25, abs=0.03)
    assert np.allclose(off[slipped], 0.07)


@pytest.mark.parametrize("landing, match", [
    ({"sigma": [0.01, 0.02]}, "sigma"),
    ({"sigma": [-0.01, 0.0, 0.0]}, "sigma"),
    ({"bias": [0.0, 0.01, 0.0]}, "bias"),
    ({"slip_rate": 1.5}, "slip_rate"),
    ({"slip_distance": -0.1}, "slip_distance"),
])
def test_a_bad_setting_is_refused_by_name(landing, match):
    with pytest.raises(ValueError, match=match):
        _landing(**landing)
