"""The global state: the true world as a centralized critic sees it, (B, S) float32.

The observation is what one UAV measures; the state is what the simulator knows and a
centralized critic (MAPPO, MADDPG, QMIX-style mixers) conditions on. It holds the true
positions (not the dead-reckoned ones), the motion the UAVs carry, where the hotspots are and
go, the wind and the time left, so that the value of a state does not have to be guessed
from D partial observations. Layout per world, D = number of UAVs, each quantity scaled by a
bound derived from the config (`StateLayout`):

| slice | quantity | scaled by | why it holds |
|---|---|---|---|
| `[0, 2D)` | UAV positions (x, y per UAV) | the area, to [-1, 1] | positions are clipped to the area |
| `[2D, 4D)` | UAV ground velocities | `uav_speed` | see below |
| `[4D, 6D)` | hotspot centres | the area, to [-1, 1] | hotspot discs reflect inside the area |
| `[6D, 8D)` | hotspot velocities over the next step | `hotspots.speed` | reflection is 1-Lipschitz per axis |
| `[8D, 8D + 2)` | the wind that acts during the next step | `wind_speed` | see below |
| `8D + 2` | t / episode.max_steps | - | in [0, 1] |

Velocities are per axis in m/s. The UAV ground velocity is the drag coupling's carried velocity,
or, under the kinematic coupling (which carries none), the last step's free-flight velocity
move / dt + wind (before the area edge stops a UAV; zero at reset). The hotspot velocity and the
wind are those of the step from t (the tracks and the wind are drawn before the episode, as
`World.upcoming` hands them to planners); at the episode's end, the last step's.

`wind_speed` is the sum of the built-in components' peaks (constant, shear and gust lie along
the mean direction, so each axis stays within it) plus 4 standard deviations of turbulence,
whether or not the components are switched on, so that the scale is the same under every wind
preset. `uav_speed` is max(initial_speed, r_max / dt + wind_speed): a commanded move is at
most r_max long, and the drag coupling's velocity is a convex combination of the previous one
and move / dt + wind. Turbulence is Gaussian and has no hard bound (per axis it exceeds 4 sigma
with probability 6e-5 a step), so the wind and the UAV velocities are clipped to [-1, 1]; so
is a wind component registered beyond the built-in ones. Every other entry stays in its
bounds by construction and is clipped only against rounding.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from uav_marl.config import EnvConfig, WindConfig
from uav_marl.core.geometry import clip

if TYPE_CHECKING:
    from uav_marl.core.world import World, WorldStep

TURBULENCE_SIGMAS = 4.0
"""Standard deviations of turbulence inside the wind scale (beyond them the state clips)."""


def wind_speed_bound(wind: WindConfig) -> float:
    """Per-axis wind speed (m/s) the built-in components reach without turbulence's tail."""
    return (wind.constant_speed + wind.shear_amplitude + wind.gust_peak
            + TURBULENCE_SIGMAS * wind.turbulence_std)


class StateLayout:
    """Where each quantity sits in the state vector, its scales and the Box bounds."""

    def __init__(self, config: EnvConfig) -> None:
        d = config.n_uavs
        self.dim = 8 * d + 3
        self.uav_position = slice(0, 2 * d)
        self.uav_velocity = slice(2 * d, 4 * d)
        self.hotspot_centre = slice(4 * d, 6 * d)
        self.hotspot_velocity = slice(6 * d, 8 * d)
        self.wind = slice(8 * d, 8 * d + 2)
        self.time = 8 * d + 2
        self.wind_speed = wind_speed_bound(config.wind) or 1.0  # no wind at all: any positive scale
        uavs = config.uavs
        self.uav_speed = max(uavs.initial_speed, uavs.r_max / config.world.dt + wind_speed_bound(config.wind))
        self.hotspot_speed = config.hotspots.speed or 1.0  # static hotspots: velocity 0 at any scale
        self.low = -np.ones(self.dim, dtype=np.float32)
        self.low[self.time] = 0.0
        self.high = np.ones(self.dim, dtype=np.float32)


@functools.lru_cache(maxsize=32)
def state_layout(config: EnvConfig) -> StateLayout:
    """The `StateLayout` of `config` (built once per config)."""
    return StateLayout(config)


def global_state(world: World, step: WorldStep) -> np.ndarray:
    """The global state (B, S) float32 of `world` after `step` (see the module docstring).

    Args:
        world: the worlds.
        step: the `WorldStep` that `world.reset` or `world.step` returned last.

    Raises:
        ValueError: when `step` is not the world's latest (its step index differs).
    """
    if step.t != world.t:
        raise ValueError(f"step: got the WorldStep of step {step.t}; the world is at step {world.t} "
                         "(pass the step that reset() or step() returned last)")
    layout = state_layout(world.config)
    batch, n_uavs = step.uav_position.shape[:2]
    kinematics, dt = world.kinematics, world.config.world.dt
    velocity = (kinematics.velocity if kinematics.velocity is not None
                else kinematics.displacement(step.move, step.wind) / dt)
    ahead = min(step.t + 1, world.max_steps)  # the step from t; at the end, the last one
    hotspot_velocity = (world.tracks[ahead] - world.tracks[ahead - 1]) / dt
    out = np.empty((batch, layout.dim), dtype=np.float32)
    out[:, layout.uav_position] = world.encoder.scale_positions(step.uav_position).reshape(batch, -1)
    out[:, layout.uav_velocity] = (velocity / layout.uav_speed).reshape(batch, -1)
    out[:, layout.hotspot_centre] = world.encoder.scale_positions(step.hotspot_centre).reshape(batch, -1)
    out[:, layout.hotspot_velocity] = (hotspot_velocity / layout.hotspot_speed).reshape(1, 2 * n_uavs)
    out[:, layout.wind] = world.wind[ahead - 1] / layout.wind_speed
    out[:, layout.time] = step.t / world.max_steps
    return clip(out, layout.low, layout.high)
