"""Motion of hotspots, UEs and UAV-BSs (SPEC sections 1 and 3)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_marl.config import EnvConfig, HotspotConfig, Registry, UAVConfig, WorldConfig
from uav_marl.core.geometry import area_bounds, clip, reflect, sample_disc, unit_vector
from uav_marl.core.streams import RandomSource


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


def sample_ue_offsets(config: EnvConfig, batch: int, rng: RandomSource) -> np.ndarray:
    """Per-episode UE offsets from their hotspot centre, uniform in the disc, (B, H, N, 2)."""
    shape = (batch, config.n_uavs, config.hotspots.ues_per_hotspot)
    return sample_disc(rng, shape, config.hotspots.radius)


def ue_positions(centres: np.ndarray, offsets: np.ndarray, jitter_std: float,
                 rng: RandomSource, world: WorldConfig) -> np.ndarray:
    """UE positions (B, H, N, 2): rigid group motion plus optional i.i.d. jitter, kept in the area."""
    positions = centres[None, :, None, :] + offsets
    if jitter_std > 0.0:
        low, high = area_bounds(world)
        positions = clip(positions + jitter_std * rng.standard_normal(positions.shape), low, high)
    return positions


class UAVKinematics:
    """Horizontal UAV motion under commanded moves and wind, at a fixed altitude.

    ``UAVKinematics(uavs, world)`` builds the coupling named by ``uavs.wind_coupling`` from
    `WIND_COUPLINGS` (a subclass of this class): 'kinematic' (the paper), p += move + wind * dt;
    'drag', the ground velocity relaxes to (move / dt + wind) with time constant
    mass / drag_coefficient, integrated exactly over the step. Positions are clipped to the
    area in both cases.

    Besides `step`, every coupling answers what a controller needs to plan a step without
    re-deriving the physics: `displacement` (where a move takes the UAV, before clipping) and
    its inverse `move_for` (the move that produces a wanted displacement).
    """

    velocity: np.ndarray | None = None
    """(B, D, 2) ground velocity carried between steps (None for couplings without state)."""

    def __new__(cls, uavs: UAVConfig | None = None, world: WorldConfig | None = None) -> UAVKinematics:
        if cls is UAVKinematics and uavs is not None:  # (without arguments: unpickling, see __setstate__)
            cls = WIND_COUPLINGS[uavs.wind_coupling]
        return super().__new__(cls)

    def __init__(self, uavs: UAVConfig, world: WorldConfig) -> None:
        self.uavs = uavs
        self.dt = world.dt
        self.low, self.high = area_bounds(world)
        self.bind()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if type(self) is UAVKinematics:  # pickled by a version before the couplings (an older checkpoint)
            self.__class__ = WIND_COUPLINGS[self.uavs.wind_coupling]
            self.bind()

    def bind(self) -> None:
        """Derive the coupling's constants from ``self.uavs`` and ``self.dt`` (none by default)."""

    def reset(self, n_worlds: int, n_uavs: int, rng: RandomSource) -> None:
        """Start an episode (a coupling with state draws it here from the scenario `Stream`, the
        worlds on axis 0)."""

    def step(self, positions: np.ndarray, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """New positions (B, D, 2) from positions (B, D, 2), moves (B, D, 2) and wind (B, 2)."""
        raise NotImplementedError

    def displacement(self, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """Displacement (B, D, 2) that `moves` (B, D, 2) under `wind` (B, 2) produce in the next step,
        before clipping to the area."""
        raise NotImplementedError

    def move_for(self, displacement: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """The moves (B, D, 2) that produce `displacement` (B, D, 2) under `wind` (B, 2): the inverse
        of `displacement` (the commanded length is not capped here)."""
        raise NotImplementedError


WIND_COUPLINGS: Registry[type[UAVKinematics]] = Registry("uavs.wind_coupling", base=UAVKinematics)
"""UAV motion models by the name of ``uavs.wind_coupling``."""


@WIND_COUPLINGS.register("kinematic")
class KinematicCoupling(UAVKinematics):
    """The paper's coupling: p += move + wind * dt."""

    def step(self, positions: np.ndarray, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        return clip(positions + moves + wind[:, None, :] * self.dt, self.low, self.high)

    def displacement(self, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        return moves + wind[:, None, :] * self.dt

    def move_for(self, displacement: np.ndarray, wind: np.ndarray) -> np.ndarray:
        return displacement - wind[:, None, :] * self.dt


@WIND_COUPLINGS.register("drag")
class DragCoupling(UAVKinematics):
    """Linear drag: the ground velocity v relaxes to v* = move / dt + wind with time constant
    tau = mass / drag_coefficient; over a step p += v* dt + (v - v*) tau (1 - exp(-dt / tau)).

    ``1 - exp(-dt / tau)`` is computed as ``-expm1(-dt / tau)``, which keeps its value where
    dt / tau is tiny (a heavy UAV, or a tiny drag coefficient, coasts on its velocity), instead
    of rounding to 0 and moving the UAV as if it were kinematic.
    """

    def bind(self) -> None:
        tau = self.uavs.mass / self.uavs.drag_coefficient
        self.decay = math.exp(-self.dt / tau)
        """Share of the velocity excess left after one step."""
        self.lag = tau * -math.expm1(-self.dt / tau)
        """Distance (per m/s of velocity excess) the excess carries the UAV in one step."""

    def reset(self, n_worlds: int, n_uavs: int, rng: RandomSource) -> None:
        """Draw the initial ground velocity: ``uavs.initial_speed`` along a uniform heading."""
        heading = rng.uniform(0.0, 2.0 * np.pi, size=(n_worlds, n_uavs))
        self.velocity = self.uavs.initial_speed * unit_vector(heading)

    def step(self, positions: np.ndarray, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        target = moves / self.dt + wind[:, None, :]
        excess = self.velocity - target
        unclipped = positions + target * self.dt + excess * self.lag
        clipped = clip(unclipped, self.low, self.high)
        # A UAV held at the edge loses its velocity across that edge.
        self.velocity = np.where(clipped == unclipped, target + excess * self.decay, 0.0)
        return clipped

    def displacement(self, moves: np.ndarray, wind: np.ndarray) -> np.ndarray:
        target = moves / self.dt + wind[:, None, :]
        return target * self.dt + (self.velocity - target) * self.lag

    def move_for(self, displacement: np.ndarray, wind: np.ndarray) -> np.ndarray:
        target = (displacement - self.velocity * self.lag) / (self.dt - self.lag)
        return (target - wind[:, None, :]) * self.dt
