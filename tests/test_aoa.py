"""AoA statistics: direction, spread in [0, 1], and the degenerate cases."""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl.core.aoa import aoa_statistics


def ring(radius=10.0, n=8, centre=(0.0, 0.0)):
    angles = 2 * np.pi * np.arange(n) / n
    return np.stack((centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)), -1)[None, None]


def test_uav_above_a_symmetric_group_has_no_direction_and_full_spread():
    direction, spread = aoa_statistics(np.zeros((1, 1, 2)), ring(), 0.0, None)
    np.testing.assert_allclose(direction, 0.0, atol=1e-9)
    np.testing.assert_allclose(spread, 1.0, atol=1e-12)


def test_far_uav_points_to_the_hotspot_with_small_spread():
    direction, spread = aoa_statistics(np.array([[[-1000.0, 0.0]]]), ring(), 0.0, None)
    np.testing.assert_allclose(direction[0, 0], [1.0, 0.0], atol=1e-4)
    assert 0.0 <= spread[0, 0] < 1e-3


def test_ue_straight_below_is_finite():
    ues = np.array([[[[0.0, 0.0], [5.0, 0.0]]]])
    direction, spread = aoa_statistics(np.zeros((1, 1, 2)), ues, 0.0, None)
    np.testing.assert_allclose(direction[0, 0], [1.0, 0.0])
    assert spread[0, 0] == pytest.approx(0.5)  # one unit vector, one undetermined azimuth
    only_below = aoa_statistics(np.zeros((1, 1, 2)), np.zeros((1, 1, 3, 2)), 0.1, np.random.default_rng(0))
    assert np.isfinite(only_below[0]).all() and only_below[1][0, 0] == 1.0


def test_noise_keeps_the_outputs_bounded():
    rng = np.random.default_rng(0)
    uavs = rng.uniform(-50, 50, (64, 3, 2))
    ues = rng.uniform(-50, 50, (64, 3, 10, 2))
    direction, spread = aoa_statistics(uavs, ues, np.deg2rad(30.0), rng)
    assert np.isfinite(direction).all() and (np.abs(direction) <= 1.0 + 1e-12).all()
    assert ((spread >= 0.0) & (spread <= 1.0)).all()
    clean_direction, _ = aoa_statistics(uavs, ues, 0.0, rng)
    assert not np.allclose(direction, clean_direction)
