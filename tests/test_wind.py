"""Wind: AR(1) statistics, gust shape and timing, shear period, constant ramp, composite."""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl.config import WindConfig, make_config
from uav_marl.core.wind import sample_wind, wind_profile


def test_ar1_stationary_std_and_lag1_correlation():
    config = make_config(wind="turbulence").wind
    profile = sample_wind(config, steps=20000, batch=8, rng=np.random.default_rng(0))
    x = profile.turbulence  # (T, B, 2)
    assert x.std() == pytest.approx(1.5, rel=0.03)
    lag1 = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert lag1 == pytest.approx(0.9, abs=0.01)
    # started in stationarity: the spread across many worlds at t = 0 is already 1.5
    start = sample_wind(config, steps=1, batch=20000, rng=np.random.default_rng(1)).turbulence[0]
    assert start.std() == pytest.approx(1.5, rel=0.03)


def test_ar1_other_parameters():
    config = WindConfig(constant=False, shear=False, gust=False, turbulence_std=0.5, turbulence_alpha=0.5)
    x = sample_wind(config, steps=20000, batch=4, rng=np.random.default_rng(2)).turbulence
    assert x.std() == pytest.approx(0.5, rel=0.03)
    assert np.mean(x[1:] * x[:-1]) / np.mean(x * x) == pytest.approx(0.5, abs=0.02)


def test_gust_shape_and_timing():
    profile = wind_profile(WindConfig(), steps=256, direction_deg=90.0)
    gust = profile.gust[:, 0, :]
    speed = gust[:, 1]  # blowing north
    assert np.allclose(gust[:, 0], 0.0)
    assert np.all(speed[:80] == 0.0) and np.all(speed[89:] == 0.0)
    t = np.arange(80, 89)
    np.testing.assert_allclose(speed[80:89], 2.5 * np.sin(np.pi * (t - 80) / 8), atol=1e-12)
    assert speed.argmax() == 84 and speed.max() == pytest.approx(2.5)


def test_shear_period_and_amplitude():
    shear = wind_profile(WindConfig(), steps=400, direction_deg=0.0).shear[:, 0, 0]
    np.testing.assert_allclose(shear[:220], shear[180:400], atol=1e-12)
    assert shear[45] == pytest.approx(1.0) and shear[135] == pytest.approx(-1.0)
    assert abs(shear[:180].mean()) < 1e-12


def test_constant_ramp_then_flat():
    constant = wind_profile(WindConfig(ramp_steps=20), steps=100, direction_deg=0.0).constant[:, 0, 0]
    assert constant[0] == 0.0 and constant[10] == pytest.approx(3.25)
    np.testing.assert_allclose(constant[20:], 6.5)
    assert wind_profile(WindConfig(ramp_steps=0), steps=3).constant[0, 0, 0] == pytest.approx(6.5)


def test_composite_is_the_sum_and_profile_draws_every_component():
    cfg = make_config(wind="gust").wind
    profile = wind_profile(cfg, steps=256)
    for part in (profile.constant, profile.shear, profile.gust, profile.turbulence):
        assert np.abs(part).max() > 0.0  # drawn even though the preset disables them
    paper = sample_wind(WindConfig(), 256, 2, np.random.default_rng(3))
    np.testing.assert_allclose(paper.total, paper.constant + paper.shear + paper.gust + paper.turbulence)
    none = sample_wind(make_config(wind="none").wind, 256, 2, np.random.default_rng(3))
    assert np.all(none.total == 0.0)


def test_direction_drawn_per_episode_unless_fixed():
    rng = np.random.default_rng(4)
    free = sample_wind(WindConfig(), 10, 64, rng)
    assert len(np.unique(free.direction_rad)) == 64
    fixed = sample_wind(WindConfig(direction_deg=30.0), 10, 64, rng)
    np.testing.assert_allclose(fixed.direction_rad, np.deg2rad(30.0))
    late = fixed.constant[-1]
    np.testing.assert_allclose(np.arctan2(late[:, 1], late[:, 0]), np.deg2rad(30.0))
