"""The per-UAV observation vector (paper eqs. 11-12, SPEC section 6).

Layout per UAV, all float32 in [-1, 1]:
``[x_0, y_0, ..., x_{H-1}, y_{H-1}, sinr, cos_aoa, sin_aoa, aoa_spread, (one-hot id)]``
positions (current first) scaled so the area maps to [-1, 1], the mean SINR of the UAV's
UEs scaled and clipped to [-1, 1], the AoA circular mean as (cos, sin) and the spread
1 - R in [0, 1]. The constant altitude of eq. 12 carries no information and is left out.
"""

from __future__ import annotations

import numpy as np

from uav_marl.config import EnvConfig
from uav_marl.core.geometry import clip


class ObservationEncoder:
    """Scales raw per-UAV features into the observation vector and gives its bounds."""

    def __init__(self, config: EnvConfig) -> None:
        obs, world = config.observation, config.world
        self.n_uavs = config.n_uavs
        self.history = obs.history
        self.centre = np.array([(world.x_min + world.x_max) / 2, (world.y_min + world.y_max) / 2])
        self.half_extent = np.array([(world.x_max - world.x_min) / 2, (world.y_max - world.y_min) / 2])
        self.sinr_center_db = obs.sinr_center_db
        self.sinr_halfrange_db = obs.sinr_halfrange_db
        self.identity = np.eye(self.n_uavs, dtype=np.float32) if obs.agent_id else None
        id_dim = self.n_uavs if obs.agent_id else 0
        # The layout, named once: positions, then SINR, AoA direction, AoA spread, one-hot.
        self.positions_slice = slice(0, 2 * self.history)
        self.sinr_index = 2 * self.history
        self.direction_slice = slice(self.sinr_index + 1, self.sinr_index + 3)
        self.spread_index = self.sinr_index + 3
        self.dim = self.spread_index + 1 + id_dim
        low = -np.ones(self.dim, dtype=np.float32)
        low[self.spread_index:] = 0.0  # spread and one-hot are non-negative
        self.low, self.high = low, np.ones(self.dim, dtype=np.float32)

    def scale_positions(self, positions: np.ndarray) -> np.ndarray:
        """Positions (..., 2) in metres, inside the area, mapped to [-1, 1]^2."""
        return (positions - self.centre) / self.half_extent

    def encode(self, scaled_history: np.ndarray, mean_sinr_db: np.ndarray, aoa_direction: np.ndarray,
               aoa_spread: np.ndarray) -> np.ndarray:
        """Observation (B, D, dim) float32.

        Args:
            scaled_history: (B, D, H, 2) `scale_positions` of the position history, current first.
            mean_sinr_db: (B, D) mean SINR of each UAV's UEs in dB.
            aoa_direction: (B, D, 2) and aoa_spread: (B, D), from `aoa_statistics`.
        """
        batch = scaled_history.shape[0]
        out = np.empty((batch, self.n_uavs, self.dim), dtype=np.float32)
        out[..., self.positions_slice] = scaled_history.reshape(batch, self.n_uavs, -1)
        out[..., self.sinr_index] = clip((mean_sinr_db - self.sinr_center_db) / self.sinr_halfrange_db, -1.0, 1.0)
        out[..., self.direction_slice] = aoa_direction
        out[..., self.spread_index] = aoa_spread
        if self.identity is not None:
            out[..., self.spread_index + 1:] = self.identity
        return out
