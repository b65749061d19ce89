"""Path loss and LoS probability against values worked out by hand from the standards.

Setting: h_BS = 100 m (the UAV), h_UT = 1.5 m, fc = 2 GHz, W = h = 20 m, h_E = 1 m.
Useful logs: log10(2) = 0.30103, log10(20) = 1.30103, log10(99) = 1.995635, log10(500) = 2.69897,
log10(11.75 * 1.5) = log10(17.625) = 1.246130.
"""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl.config import make_config
from uav_marl.core.pathloss import (
    PathLossModel,
    uma_av_los_probability,
    uma_av_shadowing_std_los_db,
    uma_breakpoint_m,
    uma_los_probability,
    uma_los_segments,
    uma_nlos_law,
)

H_BS, H_UT, FC = 100.0, 1.5, 2.0

# TR 36.814 UMa LoS, first segment: 22 log10(d) + 28 + 20 log10(2) = 22 log10(d) + 34.0206
#   d = 100:  44.0000 + 34.0206 = 78.0206
#   d = 500:  59.3773 + 34.0206 = 93.3979
#   d = 1000: 66.0000 + 34.0206 = 100.0206
# second segment (d >= d'_BP): 40 log10(d) + 7.8 - 18 log10(99) - 18 log10(0.5) + 2 log10(2)
#   d = 2000: 132.0412 + 7.8 - 35.9214 + 5.4185 + 0.6021 = 109.9404
UMA_LOS = [(100.0, 78.0206), (500.0, 93.3979), (1000.0, 100.0206), (2000.0, 109.9404)]

# TR 36.814 UMa NLoS: 161.04 - 7.1 (1.30103) + 7.5 (1.30103) - (24.37 - 3.7 (0.2)^2) (2)
#   + (43.42 - 3.1 (2)) (log10(d) - 3) + 6.0206 - (3.2 (1.246130)^2 - 4.97)
#   = 161.04 - 9.2373 + 9.7577 - 48.4440 + 37.22 (log10(d) - 3) + 6.0206 + 0.0009
#   = 119.1379 + 37.22 (log10(d) - 3)
#   d = 100: 119.1379 - 37.2200 = 81.9179;  d = 1000: 119.1379;  d = 2000: 119.1379 + 11.2043 = 130.3422
UMA_NLOS = [(100.0, 81.9179), (1000.0, 119.1379), (2000.0, 130.3422)]

# P_LoS = min(18/d, 1)(1 - e^(-d/63)) + e^(-d/63)
#   d = 25:  e^-0.396825 = 0.6724514 -> 0.72 (0.3275486) + 0.6724514 = 0.2358350 + 0.6724514 = 0.9082864
#   d = 100: e^-1.587302 = 0.2044766 -> 0.18 (0.7955234) + 0.2044766 = 0.1431942 + 0.2044766 = 0.3476708
#   d = 890: e^-14.12698 = 7.3e-7    -> 0.0202247 (1 - 7.3e-7) + 7.3e-7 = 0.0202254
UMA_PLOS = [(10.0, 1.0), (18.0, 1.0), (25.0, 0.9082864), (100.0, 0.3476708), (890.0, 0.0202254)]

# TR 36.777 UMa-AV with the aerial end at 100 m:
#   LoS 28 + 22 log10(d) + 20 log10(2): d = 100 -> 78.0206
#   NLoS -17.5 + (46 - 7 (2)) log10(d) + 20 log10(40 pi 2 / 3) = -17.5 + 32 log10(d) + 38.4624
#     d = 100 -> 84.9624;  d = 1000 -> 116.9624
#   P_LoS: d1 = max(460 (2) - 700, 18) = 220, p1 = 4300 (2) - 3800 = 4800
#     d = 500 -> 220/500 + e^(-500/4800) (1 - 0.44) = 0.44 + 0.9010751 (0.56) = 0.9446021
#   LoS shadowing std 4.64 e^(-0.66) = 4.64 (0.5168513) = 2.3981902
UMA_AV_NLOS = [(100.0, 84.9624), (1000.0, 116.9624)]
UMA_AV_PLOS = [(100.0, 1.0), (220.0, 1.0), (500.0, 0.9446021)]


UMA = PathLossModel(make_config())
UMA_AV = PathLossModel(make_config(channel__model="uma_av"))


def los_db(model, d):
    return float(model.pathloss_db(np.array([d]))[0][0])


def nlos_db(model, d):
    return float(model.pathloss_db(np.array([d]))[1][0])


@pytest.mark.parametrize(("d", "expected"), UMA_LOS)
def test_uma_los_both_segments(d, expected):
    assert los_db(UMA, d) == pytest.approx(expected, abs=2e-4)


def test_uma_breakpoint():
    # 4 (100 - 1)(1.5 - 1) 2e9 / 299792458 = 396e9 / 299792458 = 1320.914 m
    assert uma_breakpoint_m(H_BS, H_UT, FC) == pytest.approx(1320.914, abs=1e-3)
    below, above = UMA.pathloss_db(np.array([1320.0, 1322.0]))[0]
    assert below == pytest.approx(22 * np.log10(1320.0) + 34.0206, abs=2e-4)
    assert above == pytest.approx(40 * np.log10(1322.0) + 7.8 - 35.9214 + 5.4185 + 0.6021, abs=2e-4)
    near, far = uma_los_segments(H_BS, H_UT, FC)
    assert (near.slope, far.slope) == (22.0, 40.0)


@pytest.mark.parametrize(("d", "expected"), UMA_NLOS)
def test_uma_nlos(d, expected):
    assert nlos_db(UMA, d) == pytest.approx(expected, abs=2e-4)
    assert uma_nlos_law(H_BS, H_UT, FC)(np.log10(d)) == pytest.approx(expected, abs=2e-4)


@pytest.mark.parametrize(("d", "expected"), UMA_PLOS)
def test_uma_los_probability_values(d, expected):
    assert uma_los_probability(np.array([d]))[0] == pytest.approx(expected, abs=2e-6)


@pytest.mark.parametrize("probability", [uma_los_probability, lambda d: uma_av_los_probability(d, 100.0),
                                         lambda d: uma_av_los_probability(d, 40.0)])
def test_los_probability_in_unit_interval_and_decreasing(probability):
    d = np.linspace(0.0, 5000.0, 5001)
    p = probability(d)
    assert ((p >= 0.0) & (p <= 1.0)).all()
    assert (np.diff(p) <= 1e-12).all()


@pytest.mark.parametrize(("d", "expected"), UMA_AV_NLOS)
def test_uma_av_nlos(d, expected):
    assert nlos_db(UMA_AV, d) == pytest.approx(expected, abs=2e-4)


@pytest.mark.parametrize(("d", "expected"), UMA_AV_PLOS)
def test_uma_av_los_probability_values(d, expected):
    assert uma_av_los_probability(np.array([d]), H_BS)[0] == pytest.approx(expected, abs=2e-6)


def test_uma_av_los_and_shadowing():
    assert los_db(UMA_AV, 100.0) == pytest.approx(78.0206, abs=2e-4)
    assert uma_av_shadowing_std_los_db(H_BS) == pytest.approx(2.3981902, abs=1e-6)
    assert UMA_AV.shadowing_std_los_db == pytest.approx(2.3981902, abs=1e-6) and UMA_AV.shadowing_std_nlos_db == 6.0
    assert UMA.shadowing_std_los_db == 4.0 and UMA.shadowing_std_nlos_db == 6.0
    assert uma_av_los_probability(np.array([3000.0]), 120.0)[0] == 1.0  # above 100 m: always LoS


def test_short_distances_are_clamped_to_ten_metres():
    assert los_db(UMA, 1.0) == pytest.approx(22 + 34.0206, abs=2e-4)
    assert uma_los_probability(np.array([0.0]))[0] == 1.0
