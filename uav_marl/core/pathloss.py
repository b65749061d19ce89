"""3GPP path loss and LoS probability: TR 36.814 UMa and TR 36.777 UMa-AV (SPEC section 4).

The functions are the standards' formulas on arrays, written once. `PathLossModel` binds a
config (heights and carrier are fixed for a run) so that the per-step work is a log10 and a
few multiply-adds; the models live in `PATHLOSS_MODELS` by the name of ``channel.model``.

Distances: 3-D in the path-loss formulas, 2-D in the LoS probability, both clamped below at
10 m, the smallest distance the models are specified for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_marl.config import EnvConfig, Registry

SPEED_OF_LIGHT = 299_792_458.0
MIN_DISTANCE_M = 10.0


# --- TR 36.814 Table B.1.2.1-1, UMa (= ITU-R M.2135 UMa) -------------------------------------

def uma_los_probability(d2d: np.ndarray) -> np.ndarray:
    """P_LoS = min(18/d, 1) (1 - exp(-d/63)) + exp(-d/63), d the 2-D distance (m)."""
    d = np.maximum(d2d, MIN_DISTANCE_M)
    decay = np.exp(d * (-1.0 / 63.0))
    near = np.minimum(18.0 / d, 1.0)
    return near + decay * (1.0 - near)


def uma_breakpoint_m(h_bs: float, h_ut: float, fc_ghz: float, h_e: float = 1.0) -> float:
    """d'_BP = 4 h'_BS h'_UT f_c / c with effective heights h' = h - h_E."""
    return 4.0 * (h_bs - h_e) * (h_ut - h_e) * fc_ghz * 1e9 / SPEED_OF_LIGHT


@dataclass(frozen=True)
class LogLinear:
    """A path loss of the form intercept + slope log10(d) (dB)."""

    intercept: float
    slope: float

    def __call__(self, log10_d: np.ndarray) -> np.ndarray:
        return self.intercept + self.slope * log10_d


def uma_los_segments(h_bs: float, h_ut: float, fc_ghz: float, h_e: float = 1.0) -> tuple[LogLinear, LogLinear]:
    """The two UMa LoS segments, below and above d'_BP.

    d < d'_BP:  22.0 log10(d) + 28.0 + 20 log10(fc)
    d >= d'_BP: 40 log10(d) + 7.8 - 18 log10(h'_BS) - 18 log10(h'_UT) + 2 log10(fc)
    """
    near = LogLinear(28.0 + 20.0 * math.log10(fc_ghz), 22.0)
    far = LogLinear(7.8 - 18.0 * math.log10(h_bs - h_e) - 18.0 * math.log10(h_ut - h_e)
                    + 2.0 * math.log10(fc_ghz), 40.0)
    return near, far


def uma_nlos_law(h_bs: float, h_ut: float, fc_ghz: float, street_width: float = 20.0,
                 building_height: float = 20.0) -> LogLinear:
    """UMa NLoS path loss as a log-linear law in d.

    161.04 - 7.1 log10(W) + 7.5 log10(h) - (24.37 - 3.7 (h/h_BS)^2) log10(h_BS)
    + (43.42 - 3.1 log10(h_BS)) (log10(d) - 3) + 20 log10(fc) - (3.2 (log10(11.75 h_UT))^2 - 4.97)

    The last term uses h_UT (the 2018 erratum of TR 36.814).
    """
    w, h = street_width, building_height
    slope = 43.42 - 3.1 * math.log10(h_bs)
    intercept = (161.04 - 7.1 * math.log10(w) + 7.5 * math.log10(h)
                 - (24.37 - 3.7 * (h / h_bs) ** 2) * math.log10(h_bs) - 3.0 * slope
                 + 20.0 * math.log10(fc_ghz) - (3.2 * math.log10(11.75 * h_ut) ** 2 - 4.97))
    return LogLinear(intercept, slope)


def _log10_distance(d: np.ndarray) -> np.ndarray:
    return np.log10(np.maximum(d, MIN_DISTANCE_M))


def _two_segments(log_d: np.ndarray, d3d: np.ndarray, near: LogLinear, far: LogLinear,
                  breakpoint_m: float) -> np.ndarray:
    # The usual case: every link below the breakpoint (ufunc reduce: ndarray.max adds ~1 us).
    if np.maximum.reduce(d3d, axis=None, initial=0.0) < breakpoint_m:
        return near(log_d)
    return np.where(d3d < breakpoint_m, near(log_d), far(log_d))


# --- TR 36.777 Tables B-1 and B-2, UMa-AV (the aerial end at height h_aerial) ------------------

def uma_av_los_probability(d2d: np.ndarray, h_aerial: float) -> np.ndarray:
    """UMa-AV P_LoS: 1 for d <= d1, else d1/d + exp(-d/p1) (1 - d1/d); 1 above 100 m.

    p1 = 4300 log10(h) - 3800, d1 = max(460 log10(h) - 700, 18).
    """
    d = np.maximum(d2d, MIN_DISTANCE_M)
    if h_aerial > 100.0:
        return np.ones_like(d)
    p1 = 4300.0 * np.log10(h_aerial) - 3800.0
    d1 = max(460.0 * np.log10(h_aerial) - 700.0, 18.0)
    return np.where(d <= d1, 1.0, d1 / d + np.exp(-d / p1) * (1.0 - d1 / d))


def uma_av_los_law(fc_ghz: float) -> LogLinear:
    """UMa-AV LoS path loss: 28.0 + 22 log10(d) + 20 log10(fc)."""
    return LogLinear(28.0 + 20.0 * math.log10(fc_ghz), 22.0)


def uma_av_nlos_law(h_aerial: float, fc_ghz: float) -> LogLinear:
    """UMa-AV NLoS path loss: -17.5 + (46 - 7 log10(h)) log10(d) + 20 log10(40 pi fc / 3)."""
    return LogLinear(-17.5 + 20.0 * math.log10(40.0 * math.pi * fc_ghz / 3.0), 46.0 - 7.0 * math.log10(h_aerial))


def uma_av_shadowing_std_los_db(h_aerial: float) -> float:
    """UMa-AV LoS shadowing std (dB): 4.64 exp(-0.0066 h)."""
    return 4.64 * float(np.exp(-0.0066 * h_aerial))


class PathLossModel:
    """The configured channel model: P_LoS and LoS/NLoS path loss as functions of distance.

    ``PathLossModel(config)`` builds the model named by ``channel.model`` from
    `PATHLOSS_MODELS` (a subclass of this class). Heights and carrier are fixed for a run, so a
    model binds its laws once and each step costs one log10 and a few multiply-adds.

    A subclass sets `los_near`, `los_far`, `breakpoint_m` and `nlos` (or overrides
    `pathloss_db`), implements `los_probability`, and may change the default shadowing
    standard deviations (`default_shadowing_std_db`); ``channel.shadowing_std_*_db`` override them.
    """

    los_near: LogLinear
    los_far: LogLinear
    breakpoint_m: float = math.inf
    nlos: LogLinear

    def __new__(cls, config: EnvConfig | None = None) -> PathLossModel:
        if cls is PathLossModel and config is not None:  # (without arguments: unpickling, see __setstate__)
            cls = PATHLOSS_MODELS[config.channel.model]
        return super().__new__(cls)

    def __init__(self, config: EnvConfig) -> None:
        ch = config.channel
        self.model = ch.model
        self.h_bs = config.uavs.height
        self.bind(config)
        default_los_std, default_nlos_std = self.default_shadowing_std_db(config)
        self.shadowing_std_los_db = default_los_std if ch.shadowing_std_los_db is None else ch.shadowing_std_los_db
        self.shadowing_std_nlos_db = default_nlos_std if ch.shadowing_std_nlos_db is None else ch.shadowing_std_nlos_db

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if type(self) is PathLossModel:  # pickled by a version before the registry (an older checkpoint)
            self.__class__ = PATHLOSS_MODELS[self.model]

    def bind(self, config: EnvConfig) -> None:
        """Bind the model's laws to the run's heights and carrier."""
        raise NotImplementedError

    def default_shadowing_std_db(self, config: EnvConfig) -> tuple[float, float]:
        """The model's (LoS, NLoS) shadowing std in dB."""
        return 4.0, 6.0

    def los_probability(self, d2d: np.ndarray) -> np.ndarray:
        """P_LoS of links with 2-D distances `d2d`."""
        raise NotImplementedError

    def pathloss_db(self, d3d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(LoS, NLoS) path loss in dB of links with 3-D distances `d3d`."""
        log_d = _log10_distance(d3d)
        los = _two_segments(log_d, d3d, self.los_near, self.los_far, self.breakpoint_m)
        return los, self.nlos(log_d)


PATHLOSS_MODELS: Registry[type[PathLossModel]] = Registry("channel.model", base=PathLossModel)
"""Channel models by the name of ``channel.model``."""


@PATHLOSS_MODELS.register("uma")
class UMaModel(PathLossModel):
    """TR 36.814 UMa with the UAV as the BS (SPEC section 4)."""

    def bind(self, config: EnvConfig) -> None:
        ch, h_ut = config.channel, config.hotspots.ue_height
        self.los_near, self.los_far = uma_los_segments(self.h_bs, h_ut, ch.carrier_ghz, ch.environment_height)
        self.breakpoint_m = uma_breakpoint_m(self.h_bs, h_ut, ch.carrier_ghz, ch.environment_height)
        self.nlos = uma_nlos_law(self.h_bs, h_ut, ch.carrier_ghz, ch.street_width, ch.building_height)

    def los_probability(self, d2d: np.ndarray) -> np.ndarray:
        return uma_los_probability(d2d)


@PATHLOSS_MODELS.register("uma_av")
class UMaAVModel(PathLossModel):
    """TR 36.777 UMa-AV with the UAV as the aerial end (22.5-100 m)."""

    def bind(self, config: EnvConfig) -> None:
        self.los_near = self.los_far = uma_av_los_law(config.channel.carrier_ghz)
        self.breakpoint_m = math.inf
        self.nlos = uma_av_nlos_law(self.h_bs, config.channel.carrier_ghz)

    def default_shadowing_std_db(self, config: EnvConfig) -> tuple[float, float]:
        return uma_av_shadowing_std_los_db(self.h_bs), 6.0

    def los_probability(self, d2d: np.ndarray) -> np.ndarray:
        return uma_av_los_probability(d2d, self.h_bs)
