"""Angle-of-arrival statistics of a UAV's own UEs, as measured at the UAV (SPEC section 6).

The circular mean is encoded as (cos, sin) and the spread as 1 - R, with R the mean
resultant length: bounded in [0, 1], unlike the circular standard deviation sqrt(-2 ln R),
which diverges as R -> 0, the very case of a UAV right above its hotspot.
"""

from __future__ import annotations

import numpy as np

from uav_marl.core.arrays import axis_mean
from uav_marl.core.geometry import norm2d
from uav_marl.core.streams import RandomSource

_TINY = 1e-12
_MIN_RESULTANT = 1e-6
"""Below this mean resultant length the direction fades smoothly to (0, 0): it is only noise."""


def aoa_statistics(uav_positions: np.ndarray, ue_positions: np.ndarray, noise_std_rad: float,
                   rng: RandomSource | None) -> tuple[np.ndarray, np.ndarray]:
    """Circular mean direction and spread of the azimuths of each UAV's own UEs.

    A UE straight below the UAV has no azimuth; it enters the mean as a zero vector, which is
    the expected contribution of an azimuth that is uniformly undetermined.

    Args:
        uav_positions: (B, D, 2).
        ue_positions: (B, D, N, 2), hotspot d served by UAV d.
        noise_std_rad: std of Gaussian noise added to each measured azimuth (0: exact).
        rng: generator or `Stream` for the measurement noise (unused, and may be None, without noise).

    Returns:
        direction (B, D, 2): cos and sin of the circular mean, both 0 when R = 0;
        spread (B, D): 1 - R in [0, 1].
    """
    rel = ue_positions - uav_positions[:, :, None, :]
    dist = norm2d(rel)
    if noise_std_rad > 0.0:
        azimuth = np.arctan2(rel[..., 1], rel[..., 0]) + noise_std_rad * rng.standard_normal(dist.shape)
        unit = np.stack((np.cos(azimuth), np.sin(azimuth)), axis=-1) * (dist > _TINY)[..., None]
    else:
        unit = rel / np.maximum(dist, _TINY)[..., None]
    resultant = axis_mean(unit, -2)
    length = np.minimum(norm2d(resultant), 1.0)
    return resultant / np.maximum(length, _MIN_RESULTANT)[..., None], 1.0 - length
