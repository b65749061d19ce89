"""Motion of hotspots, UEs and UAV-BSs (SPEC sections 1 and 3)."""

from __future__ import annotations

import numpy as np

from uav_marl.config import EnvConfig, HotspotConfig, UAVConfig, WorldConfig
from uav_marl.core.geometry import area_bounds, clip, reflect, sample_disc, unit_vector


def hotspot_tracks(hotspots: HotspotConfig, world: WorldConfig, steps: int) -> np.ndarray:
    """Hotspot centres at t = 0..steps, shape (steps + 1, H, 2).

    Hotspots move in a straight line at constant speed and reflect so that their whole disc
    stays inside the area. The tracks are the same in every episode (only UE offsets vary).
    """
    low, high = area_bounds(world, margin=hotspots.radius)
    start = np.asarray(hotspots.centres, dtype=np.float64)
    velocity = hotspots.speed * unit_vector(np.deg2rad(hotspots.heading_deg))
    t = world.dt * np.arange(steps + 1, dtype=np.float64)[:, None, None]
    folded = reflect(start[None] + velocity * t, low, high)
    # A centre on the edge of a degenerate axis (zero span) stays put.
    return np.where(high > low, folded, start[None])


def sample_ue_offsets(config: EnvConfig, batch: int, rng: np.random.Generator) -> np.ndarray:
    """Per-episode UE offsets from their hotspot centre, uniform in the disc, (B, H, N, 2)."""
    shape = (batch, config.n_uavs, config.hotspots.ues_per_hotspot)
    return sample_disc(rng, shape, config.hotspots.radius)


def ue_positions(centres: np.ndarray, offsets: np.ndarray, jitter_std: float,
                 rng: np.random.Generator, world: WorldConfig) -> np.ndarray:
    """UE positions (B, H, N, 2): rigid group motion plus optional i.i.d. jitter, kept in the area."""
    positions = centres[None, :, None, :] + offsets
    if jitter_std > 0.0:
        low, high = area_bounds(world)
        positions = clip(positions + jitter_std * rng.standard_normal(positions.shape), low, high)
    return positions


class UAVKinematics:
    """Horizontal UAV motion under commanded moves and wind, at a fixed altitude.

    'kinematic' coupling (the paper): p += move + wind * dt. 'drag' coupling: the ground
    velocity relaxes to (move / dt + wind) with time constant mass / drag_coefficient, integrated
    exactly over the step. Positions are clipped to the area in both cases.
    """

    def __init__(self, uavs: UAVConfig, world: WorldConfig) -> None:
        self.uavs = uavs
        self.dt = world.dt
        self.low, self.high = area_bounds(world)
        self.velocity: np.ndarray | None = None

    def reset(self, n_worlds: int, n_uavs: int, rng: np.random.Generator) -> None:
        """Draw the initial ground velocity of the drag coupling (unused by 'kinematic')."""
        if self.uavs.wind_coupling == "drag":
            heading = rng.uniform(0.0, 2.0 * np.pi, size=(n_worlds, n_uavs))
            self.velocity = self.uavs.initial_speed * unit_vector(heading)

    def step(self, positions: np.ndarray, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """New positions (B, D, 2) from positions (B, D, 2), moves (B, D, 2) and wind (B, 2)."""
        wind = wind[:, None, :]
        if self.uavs.wind_coupling == "kinematic":
            return clip(positions + moves + wind * self.dt, self.low, self.high)
        tau = self.uavs.mass / self.uavs.drag_coefficient
        decay = np.exp(-self.dt / tau)
        target = moves / self.dt + wind
        excess = self.velocity - target
        unclipped = positions + target * self.dt + excess * tau * (1.0 - decay)
        clipped = clip(unclipped, self.low, self.high)
        # A UAV held at the edge loses its velocity across that edge.
        self.velocity = np.where(clipped == unclipped, target + excess * decay, 0.0)
        return clipped
