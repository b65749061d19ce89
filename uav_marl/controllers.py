"""Controllers that need no learning, behind the same `Policy` interface as trained agents.

- `static`: commands no move, so the UAVs drift with the wind (no compensation at all);
- `hover_oracle`: knows its hotspot's centre and the wind, flies to the centre and cancels the
  wind every step (the paper's "static UAV-BSs above hotspots" reference; exact under both wind
  couplings);
- `aoa_follow`: GPS-free feedback on the UAV's own observation only: it flies along the AoA
  circular mean, with a step length from the AoA spread, and so corrects wind drift afterwards;
- `position_oracle`: each step, the positions that maximise R_fair for the true next UE
  positions under the expected channel, by projected gradient ascent from the hover positions
  within what r_max and the wind allow: the upper bound a policy can approach (kinematic
  coupling only).

Oracles get the world in `reset` and read only its public planning API: `World.upcoming`
(the next hotspot centres, UE positions and wind) and the motion model's `displacement` /
`move_for` (``world.kinematics``), besides the `WorldStep` they act on. They re-derive no physics.
Controllers live in `CONTROLLERS` by name; `make_controller` builds one. These four are built in; a
new one is one registration (ARCHITECTURE.md's recipe), then a target of `uav-marl evaluate`, `animate`
and the demo.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uav_marl.config import ConfigError, EnvConfig, Registry
from uav_marl.core import ACTION_MAPPINGS, World, WorldStep
from uav_marl.core.aoa import aoa_statistics
from uav_marl.core.channel import Channel
from uav_marl.core.geometry import area_bounds, cap_length, clip, link_distances, norm2d, sample_disc
from uav_marl.core.observation import ObservationEncoder
from uav_marl.core.radio import effective_sinr, fair_rate, link_weights, ue_rates_mbps
from uav_marl.policy import Policy

CONTROLLERS: Registry[type[Policy]] = Registry("controller")
"""Controllers by name: classes built as ``cls(config)`` that follow the `Policy` interface."""


def commanded_action(moves: np.ndarray, config: EnvConfig) -> np.ndarray:
    """The actions that command displacements `moves` (B, D, 2) under the config's action mapping."""
    return ACTION_MAPPINGS[config.uavs.action_mapping].action(moves, config.uavs.r_max)


@CONTROLLERS.register("static")
class StaticController:
    """No commanded move: r = 0 every step."""

    name = "static"

    def __init__(self, config: EnvConfig) -> None:
        self.config = config

    def reset(self, world: World) -> None:
        pass

    def act(self, step: WorldStep) -> np.ndarray:
        return commanded_action(np.zeros(step.uav_position.shape), self.config)


@CONTROLLERS.register("hover_oracle")
class HoverOracle:
    """Flies to its hotspot's next centre and cancels the coming step's wind.

    The motion model inverts the step (`move_for`), so the wind is cancelled exactly under
    both couplings (under drag the UAV's velocity response is inverted).
    """

    name = "hover_oracle"

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.world: World | None = None

    def reset(self, world: World) -> None:
        self.world = world

    def target_moves(self, step: WorldStep) -> np.ndarray:
        """Moves (B, D, 2) that would put each UAV on its hotspot's centre after the step."""
        upcoming = self.world.upcoming(step.t)
        return self.world.kinematics.move_for(upcoming.hotspot_centre - step.uav_position, upcoming.wind)

    def act(self, step: WorldStep) -> np.ndarray:
        return commanded_action(self.target_moves(step), self.config)


@CONTROLLERS.register("aoa_follow")
class AoAFollow:
    """GPS-free feedback from the UAV's own AoA statistics (and nothing else).

    The AoA circular mean points at the UEs; the spread 1 - R shrinks as the UAV moves away.
    The controller inverts the expected spread of a uniform disc of the hotspot's radius seen
    from horizontal distance rho (tabulated once) to estimate rho, then flies rho along the
    mean direction, capped at r_max. Wind and hotspot motion are corrected by the feedback of
    the next step.
    """

    name = "aoa_follow"

    def __init__(self, config: EnvConfig, layouts: int = 200) -> None:
        self.config = config
        obs = config.observation
        encoder = ObservationEncoder(config)
        self.direction_slice, self.spread_index = encoder.direction_slice, encoder.spread_index
        # The expected spread at each distance, over random hotspots of the configured size and
        # noise, measured with the simulator's own AoA code. A fixed generator: this is a
        # quadrature, not an episode draw.
        radius = config.hotspots.radius
        rng = np.random.default_rng(0)
        self.distances = np.concatenate(([0.0], np.geomspace(radius / 100, 40 * radius, 200)))
        ues = sample_disc(rng, (layouts, 1, config.hotspots.ues_per_hotspot), radius)
        uavs = np.stack((-self.distances, np.zeros_like(self.distances)), -1)
        spreads = [aoa_statistics(np.broadcast_to(uav, (layouts, 1, 2)), ues, np.radians(obs.aoa_noise_deg), rng)[1]
                   for uav in uavs]
        mean_spread = np.array([s.mean() for s in spreads])
        self.spreads = np.maximum.accumulate(mean_spread[::-1])[::-1]  # non-increasing in distance

    def reset(self, world: World) -> None:
        pass

    def estimated_distance(self, spread: np.ndarray) -> np.ndarray:
        """Horizontal distance to the hotspot centre that explains an AoA spread."""
        return np.interp(-spread, -self.spreads, self.distances)

    def act(self, step: WorldStep) -> np.ndarray:
        return self.act_on(step.observation)

    def act_on(self, observation: np.ndarray) -> np.ndarray:
        """Actions (..., D, 2) from the UAVs' observations (..., D, obs_dim) alone."""
        obs = observation.astype(np.float64)
        direction = obs[..., self.direction_slice]
        distance = self.estimated_distance(obs[..., self.spread_index])
        return commanded_action(direction * distance[..., None], self.config)


@CONTROLLERS.register("position_oracle")
class PositionOracle:
    """Per step, the UAV positions maximising expected R_fair over the reachable discs.

    The objective is R_fair of the true UE positions after the step under the expected channel
    (path loss weighted by P_LoS, no shadowing, no fading), computed with the simulator's own
    channel and radio code. Projected gradient ascent (central differences) starts from the
    hover positions; each UAV stays within r_max of where the wind alone would carry it.
    """

    name = "position_oracle"

    def __init__(self, config: EnvConfig, iterations: int = 12, step_m: float = 8.0, probe_m: float = 1.0) -> None:
        if config.uavs.wind_coupling != "kinematic":
            raise ConfigError("position_oracle: models the kinematic wind coupling only; got uavs.wind_coupling "
                              f"= {config.uavs.wind_coupling!r}")
        self.config = config
        self.iterations, self.step_m, self.probe_m = iterations, step_m, probe_m
        channel = dataclasses.replace(config.channel, los="expected", shadowing=False, fading=False)
        self.expected = dataclasses.replace(config, channel=channel)
        self.hover = HoverOracle(config)
        self.low, self.high = area_bounds(config.world)
        self.height_gap = config.uavs.height - config.hotspots.ue_height
        self.weights = link_weights(config.n_uavs)
        self.channels: dict[int, Channel] = {}

    def reset(self, world: World) -> None:
        self.world = world
        self.hover.reset(world)

    def _channel(self, batch: int) -> Channel:
        if batch not in self.channels:
            channel = Channel(self.expected, batch)
            channel.reset(None, None, None)  # nothing random is left to draw
            self.channels[batch] = channel
        return self.channels[batch]

    def expected_fair_rate(self, positions: np.ndarray, ues: np.ndarray) -> np.ndarray:
        """Expected R_fair (B,) of UAV positions (B, D, 2) for UE positions (B, D, N, 2)."""
        channel = self._channel(positions.shape[0])
        rx = channel.link_power(*link_distances(positions, ues, self.height_gap))
        sinr = effective_sinr(rx, None, channel.noise_mw, self.weights)
        return fair_rate(ue_rates_mbps(sinr, self.config.channel.bandwidth_mhz), self.config.metrics.rate_floor_mbps)

    def _project(self, positions: np.ndarray, drifted: np.ndarray) -> np.ndarray:
        """Positions moved into the reachable disc around `drifted`, and into the area."""
        return clip(drifted + cap_length(positions - drifted, self.config.uavs.r_max), self.low, self.high)

    def act(self, step: WorldStep) -> np.ndarray:
        upcoming = self.world.upcoming(step.t)
        drifted = step.uav_position + self.world.kinematics.displacement(np.zeros(step.uav_position.shape),
                                                                         upcoming.wind)
        ues = upcoming.ue_position
        positions = self._project(drifted + self.hover.target_moves(step), drifted)  # the hover positions
        best = self.expected_fair_rate(positions, ues)
        batch, n_uavs, _ = positions.shape
        step_m = self.step_m
        for _ in range(self.iterations):
            gradient = np.zeros_like(positions)
            for d in range(n_uavs):
                for axis in range(2):
                    probe = np.zeros_like(positions)
                    probe[:, d, axis] = self.probe_m
                    gradient[:, d, axis] = (self.expected_fair_rate(positions + probe, ues)
                                            - self.expected_fair_rate(positions - probe, ues)) / (2 * self.probe_m)
            norm = np.maximum(norm2d(gradient.reshape(batch, -1, 2)).max(axis=1), 1e-12)[:, None, None]
            candidate = self._project(positions + step_m * gradient / norm, drifted)
            value = self.expected_fair_rate(candidate, ues)
            better = value > best
            positions = np.where(better[:, None, None], candidate, positions)
            best = np.maximum(best, value)
            step_m *= 0.7
        return commanded_action(positions - drifted, self.config)


def make_controller(name: str, config: EnvConfig) -> Policy:
    """The controller called `name` for `config`.

    Raises:
        ConfigError: for a name that is not in `CONTROLLERS` (the message lists them).
    """
    return CONTROLLERS[name](config)
