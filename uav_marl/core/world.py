"""The simulator: B independent worlds stepped together, plain numpy, no RL API.

Every face of the package (the PettingZoo env, the centralized gymnasium env and the batched
vector env) is a thin layer over `World`; the formulas live in the modules it composes.

Randomness: `reset(seed)` derives one generator per concern (scenario, wind, LoS, shadowing,
fading, AoA noise, UE jitter) from ``SeedSequence(seed)``, each held as a `Stream`
(`uav_marl.core.streams`). The same seed gives the same episode bit for bit, and switching one
random part off leaves the draws of the others unchanged, so ablations compare like with like. A
reset without a seed continues the generators. With ``seeding="per_world"`` every world has its
own generators (world b's from ``SeedSequence(seed + b)``) and is, bit for bit, a single World
reset with seed + b.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_marl.config import ConfigError, EnvConfig, is_integer
from uav_marl.core.aoa import aoa_statistics
from uav_marl.core.arrays import axis_mean, real_array
from uav_marl.core.channel import FADING_SAMPLERS, Channel
from uav_marl.core.geometry import ACTION_MAPPINGS, area_bounds, clip, link_distances, norm2d
from uav_marl.core.mobility import UAVKinematics, hotspot_tracks, sample_ue_offsets, ue_positions
from uav_marl.core.observation import ObservationEncoder
from uav_marl.core.radio import (
    effective_sinr,
    fair_rate_from_shares,
    fair_rate_per_uav,
    link_weights,
    sinr_db,
    sum_throughput_mbps,
    ue_rates_mbps,
)
from uav_marl.core.reward import REWARD_KINDS
from uav_marl.core.state import global_state
from uav_marl.core.streams import SEEDINGS, Seeding, Stream, world_streams
from uav_marl.core.wind import WIND_COMPONENTS, sample_wind

STREAMS = ("scenario", "wind", "los", "shadowing", "fading", "measurement", "jitter")
PHYSICS_FIELDS = ("uav_position", "uav_position_estimate", "hotspot_centre", "ue_position", "wind",
                  "drift", "ue_sinr_db", "ue_rate_mbps", "fair_share", "r_fair", "sum_throughput_mbps")
"""The WorldStep fields that the env faces put in their info dicts."""


@dataclass(frozen=True)
class WorldStep:
    """Everything one reset or step produces, for all B worlds (leading axis)."""

    t: int
    """Step index after this transition (0 after reset)."""
    truncated: bool
    """True when the episode has reached its length (all worlds together)."""
    observation: np.ndarray
    """(B, D, obs_dim) float32."""
    reward: np.ndarray
    """(B, D) per-agent reward."""
    uav_position: np.ndarray
    """(B, D, 2) true horizontal UAV positions (m)."""
    uav_position_estimate: np.ndarray
    """(B, D, 2) the positions the observation uses (true under GPS, dead-reckoned otherwise)."""
    hotspot_centre: np.ndarray
    """(B, D, 2) hotspot centres (m)."""
    ue_position: np.ndarray
    """(B, D, N, 2) UE positions (m), hotspot d served by UAV d."""
    wind: np.ndarray
    """(B, 2) wind velocity (m/s) that acted during the step (zero at reset)."""
    drift: np.ndarray
    """(B, D) horizontal displacement not commanded in the step (wind and edge clipping), m."""
    move: np.ndarray
    """(B, D, 2) the displacement the step's actions commanded (m), after the action mapping (zero at
    reset): what the UAVs were told to fly, before wind and clipping."""
    ue_sinr_db: np.ndarray
    """(B, D, N) effective SINR per UE (dB)."""
    ue_rate_mbps: np.ndarray
    """(B, D, N) rate per UE (Mbps)."""
    fair_share: np.ndarray
    """(B, D) each UAV's share of R_fair."""
    r_fair: np.ndarray
    """(B,) R_fair = sum of log10 rates (eq. 9)."""
    sum_throughput_mbps: np.ndarray
    """(B,) sum of UE rates (Mbps)."""

    def physics(self, index: int) -> dict[str, Any]:
        """The raw physics of world `index` (the info dict of the env faces)."""
        info: dict[str, Any] = {"t": self.t}
        info.update((name, getattr(self, name)[index]) for name in PHYSICS_FIELDS)
        return info


@dataclass(frozen=True)
class Upcoming:
    """What the next transition (t -> t + 1) brings that is known before it is taken.

    Oracles and planners read this instead of the World's internals.
    """

    t: int
    """The step the transition starts from."""
    hotspot_centre: np.ndarray
    """(B, D, 2) hotspot centres at t + 1 (m)."""
    ue_position: np.ndarray
    """(B, D, N, 2) UE positions at t + 1 as the rigid groups carry them (centre plus the episode's
    offsets); per-step jitter (``hotspots.ue_jitter_std``) is drawn during the step and not included."""
    wind: np.ndarray
    """(B, 2) the wind velocity (m/s) that acts during the transition."""


MEMORY_LIMIT_BYTES = 4 * 2**30
"""The largest working set `World` accepts; beyond it construction fails, not a later step."""


def memory_estimate(config: EnvConfig, batch_size: int, seeding: Seeding = "batch") -> int:
    """About how many bytes `World(config, batch_size, seeding)` holds.

    The per-episode wind (one array of steps x B x 2 per registered wind component, and their sum)
    and the per-step fading arrays (a few of B x H x N x D x K float32) dominate. Seeded per world,
    the fading sampler holds what B single worlds' samplers hold.
    """
    links = batch_size * config.n_ues * config.n_uavs
    episode = (len(WIND_COMPONENTS) + 1) * config.episode.max_steps * batch_size * 2 * 8
    per_step = 6 * links * 8 + (4 * links * config.channel.n_prb * 4 if config.channel.fading else 0)
    steps = config.episode.max_steps
    sampler = FADING_SAMPLERS[config.channel.fading_sampler]
    samplers = batch_size if seeding == "per_world" else 1
    fading = (samplers * sampler.memory_bytes(links // samplers, steps, config.channel.n_prb)
              if config.channel.fading else 0)
    return episode + per_step + fading


def check_memory(config: EnvConfig, batch_size: int, seeding: Seeding = "batch") -> None:
    """Refuse, with the numbers, a configuration whose `memory_estimate` is above MEMORY_LIMIT_BYTES."""
    total = memory_estimate(config, batch_size, seeding)
    if total > MEMORY_LIMIT_BYTES:
        raise ConfigError(f"World: about {total / 2**30:.1f} GiB for batch_size={batch_size}, "
                         f"episode.max_steps={config.episode.max_steps}, {config.n_ues} UEs x {config.n_uavs} UAVs "
                         f"x channel.n_prb={config.channel.n_prb}; allowed: up to {MEMORY_LIMIT_BYTES / 2**30:.0f} "
                         "GiB (use fewer worlds, shorter episodes, fewer UEs or PRBs, or channel.fading=false)")


class World:
    """B independent copies of the paper's world, stepped in lockstep.

    Args:
        config: the environment configuration (default: the paper's).
        batch_size: number of worlds B.
        seeding: ``"batch"``, one generator per concern draws for all B worlds at once, or
            ``"per_world"``, each world draws from its own generators, world b being a single World
            reset with seed + b (see `reset` and `uav_marl.core.streams`).
    """

    def __init__(self, config: EnvConfig | None = None, batch_size: int = 1, seeding: Seeding = "batch") -> None:
        if not is_integer(batch_size) or batch_size < 1:
            raise ValueError(f"batch_size: got {batch_size!r}; allowed: an integer >= 1")
        if seeding not in SEEDINGS:
            raise ValueError(f"seeding: got {seeding!r}; allowed: {', '.join(map(repr, SEEDINGS))}")
        batch_size = int(batch_size)
        self.config = config or EnvConfig()
        cfg = self.config
        check_memory(cfg, batch_size, seeding)
        self.batch_size = batch_size
        self.seeding = seeding
        self.n_uavs = cfg.n_uavs
        self.max_steps = cfg.episode.max_steps
        self.low, self.high = area_bounds(cfg.world)
        self.tracks = hotspot_tracks(cfg.hotspots, cfg.world, self.max_steps)
        # The tracks are the same in every world; each step hands out a fresh (B, D, 2) copy.
        self.batched_tracks = np.broadcast_to(self.tracks[:, None],
                                              (self.max_steps + 1, batch_size, *self.tracks.shape[1:]))
        self.height_gap = cfg.uavs.height - cfg.hotspots.ue_height
        self.kinematics = UAVKinematics(cfg.uavs, cfg.world)
        """The UAV motion model (`UAVKinematics`): `displacement` and `move_for` plan a step."""
        self.action_mapping = ACTION_MAPPINGS[cfg.uavs.action_mapping]
        self.reward_kind = REWARD_KINDS[cfg.reward.kind]
        self.channel = Channel(cfg, batch_size)
        self.encoder = ObservationEncoder(cfg)
        self.link_weights = link_weights(self.n_uavs)
        self.aoa_noise_rad = math.radians(cfg.observation.aoa_noise_deg)
        self.dead_reckoning = cfg.observation.position_source == "dead_reckoning"
        self.rng: dict[str, Stream] | None = None
        """The `Stream` of each concern of `STREAMS` (None before the first reset)."""
        self.t = 0
        self.started = False

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # A World pickled by a version before the registries (in an older checkpoint) lacks these.
        if "action_mapping" not in state:
            self.action_mapping = ACTION_MAPPINGS[self.config.uavs.action_mapping]
            self.reward_kind = REWARD_KINDS[self.config.reward.kind]
        # One saved before the streams holds plain generators, each drawing for the whole batch.
        if "seeding" not in state:
            self.seeding = "batch"
            if self.rng is not None:
                self.rng = {name: Stream(generator) for name, generator in self.rng.items()}

    def start_positions(self, override: np.ndarray | None = None) -> np.ndarray:
        """UAV start positions (B, D, 2) for the configured start layout or an override."""
        shape = (self.batch_size, self.n_uavs, 2)
        if override is not None:
            positions = np.asarray(override, dtype=np.float64)
            if positions.shape not in (shape, shape[1:]):
                raise ValueError(f"uav_positions: got shape {positions.shape}; expected {shape[1:]} or {shape}")
            if not np.isfinite(positions).all() or (positions < self.low).any() or (positions > self.high).any():
                raise ValueError(f"uav_positions: every position must be finite and inside the area "
                                 f"[{self.low[0]:g}, {self.high[0]:g}] x [{self.low[1]:g}, {self.high[1]:g}]")
            return np.broadcast_to(positions, shape).copy()
        start = self.config.episode.start
        if start == "random":
            return self.rng["scenario"].uniform(self.low, self.high, size=shape)
        layout = self.config.episode.eval_a_starts if start == "eval-a" else self.config.episode.eval_b_starts
        return np.broadcast_to(np.asarray(layout, dtype=np.float64), shape).copy()

    def reset(self, seed: int | None = None, uav_positions: np.ndarray | None = None) -> WorldStep:
        """Start a new episode in every world.

        Every world starts together (the worlds run in lockstep).

        Args:
            seed: seeds all generators (None: continue them; fresh entropy on first use). Seeded per
                world, world b's generators are those of a single World reset with seed + b.
            uav_positions: optional start positions (D, 2) or (B, D, 2), overriding the layout.
        """
        if seed is not None or self.rng is None:
            self.rng = world_streams(STREAMS, self.seeding, self.batch_size, seed)
        cfg, rng = self.config, self.rng
        self.position = self.start_positions(uav_positions)
        self.estimate = self.position.copy()
        scaled = self.encoder.scale_positions(self.position)
        self.scaled_history = np.repeat(scaled[:, :, None, :], cfg.observation.history, axis=2)
        self.offsets = sample_ue_offsets(cfg, self.batch_size, rng["scenario"])
        self.kinematics.reset(self.batch_size, self.n_uavs, rng["scenario"])
        self.wind_profile = sample_wind(cfg.wind, self.max_steps, self.batch_size, rng["wind"])
        self.wind = self.wind_profile.total
        self.channel.reset(rng["los"], rng["shadowing"], rng["fading"])
        self.t = 0
        self.started = True
        no_motion = np.zeros((self.batch_size, self.n_uavs))
        return self._measure(np.zeros((self.batch_size, 2)), no_motion, np.zeros((self.batch_size, self.n_uavs, 2)))

    def upcoming(self, t: int | None = None) -> Upcoming:
        """What the transition from step `t` (default: the current step) to t + 1 will bring:
        the next hotspot centres and rigid UE positions, and the wind acting during it.

        Raises:
            RuntimeError: before the first reset.
            ValueError: for a step outside the episode (t must be in [0, episode.max_steps)).
        """
        if not self.started:
            raise RuntimeError("upcoming() before reset(): call reset() first")
        t = self.t if t is None else t
        if not is_integer(t) or not 0 <= t < self.max_steps:
            raise ValueError(f"t: got {t!r}; allowed: a step from 0 to {self.max_steps - 1} (the episode has "
                             f"{self.max_steps} transitions)")
        return Upcoming(t=int(t), hotspot_centre=self.batched_tracks[t + 1],
                        ue_position=self.tracks[t + 1][None, :, None, :] + self.offsets, wind=self.wind[t])

    def state(self, step: WorldStep) -> np.ndarray:
        """The global state (B, S) float32 after `step`, the WorldStep returned last: true UAV and
        hotspot positions and velocities, the wind and the time (layout: `uav_marl.core.state`)."""
        return global_state(self, step)

    def check_actions(self, actions: np.ndarray) -> np.ndarray:
        """Validate actions (B, D, 2): real numbers, right shape, finite. Returns them as float64.

        Raises:
            TypeError: for values that are not real numbers (strings, complex numbers).
            ValueError: for a wrong shape or NaN / inf.
        """
        actions = real_array(actions, "actions")
        expected = (self.batch_size, self.n_uavs, 2)
        if actions.shape != expected:
            raise ValueError(f"actions: got shape {actions.shape}; expected {expected}")
        if not np.isfinite(actions).all():
            raise ValueError("actions: contain NaN or inf; every action must be finite")
        return actions

    def step(self, actions: np.ndarray) -> WorldStep:
        """Advance every world by one step.

        Args:
            actions: (B, D, 2) policy outputs in [-1, 1] mapped by ``uavs.action_mapping``; finite
                values outside the range are clipped (see `uav_marl.core.geometry.action_to_move`).

        Raises:
            RuntimeError: before the first reset or after the episode has ended.
            TypeError: for actions that are not real numbers (the state is left untouched).
            ValueError: for a wrong shape or non-finite actions (the state is left untouched).
        """
        if not self.started:
            raise RuntimeError("step() before reset(): call reset() first")
        if self.t >= self.max_steps:
            raise RuntimeError(f"step() after the episode ended at step {self.max_steps}: call reset()")
        wind, drift, moves = self._move_uavs(self.check_actions(actions))
        self.t += 1
        self.channel.advance_shadowing(self.rng["shadowing"])
        return self._measure(wind, drift, moves)

    def stage_calls(self, actions: np.ndarray) -> dict[str, Callable[[], Any]]:
        """Each stage of a step as a zero-argument callable on the current state, for profiling.

        The stages are what a step costs: 'mobility' (actions and wind move the UAVs, UEs are
        placed), 'channel' (distances, LoS state, path loss, shadowing), 'fading', 'metrics'
        (SINR, rates, R_fair shares), 'aoa' and 'observation'. The inputs of the later stages are
        computed once, here, from the current state, so each stage can be timed on its own
        (`uav_marl.bench`). Calling 'mobility', 'channel' or 'fading' advances the world's state
        (positions, shadowing, fading draws): profile a world that serves nothing else.

        Args:
            actions: (B, D, 2) actions for the 'mobility' stage.
        """
        if not self.started:
            raise RuntimeError("stage_calls() before reset(): call reset() first")
        actions = self.check_actions(actions)
        ues = self._place_ues()
        rx, fading = self._link_power(ues), self._fading()
        ue_sinr_db, _, _ = self._radio(rx, fading)
        aoa = self._aoa(ues)
        return {
            "mobility": lambda: (self._move_uavs(actions), self._place_ues()),
            "channel": lambda: (self._link_power(ues), self.channel.advance_shadowing(self.rng["shadowing"])),
            "fading": self._fading,
            "metrics": lambda: self._radio(rx, fading),
            "aoa": lambda: self._aoa(ues),
            "observation": lambda: self._observe(ue_sinr_db, aoa),
        }

    # The stages below are what a step costs; `stage_calls` hands them out for profiling.

    def _move_uavs(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mobility: apply actions and the step's wind; returns (wind, drift, commanded moves)."""
        moves = self.action_mapping.move(actions, self.config.uavs.r_max)
        wind = self.wind[self.t]
        previous = self.position
        self.position = self.kinematics.step(previous, moves, wind)
        uncommanded = self.position - previous - moves
        self.estimate = (clip(self.estimate + moves, self.low, self.high) if self.dead_reckoning
                         else self.position)
        scaled = self.encoder.scale_positions(self.estimate)[:, :, None, :]
        self.scaled_history = np.concatenate((scaled, self.scaled_history[:, :, :-1]), axis=2)
        return wind, norm2d(uncommanded), moves

    def _place_ues(self) -> np.ndarray:
        """Mobility: UE positions (B, H, N, 2) at the current step."""
        cfg = self.config
        return ue_positions(self.tracks[self.t], self.offsets, cfg.hotspots.ue_jitter_std, self.rng["jitter"],
                            cfg.world)

    def _link_power(self, ues: np.ndarray) -> np.ndarray:
        """Channel: distances, LoS state, path loss and shadowing -> mean link power (mW)."""
        return self.channel.link_power(*link_distances(self.position, ues, self.height_gap))

    def _fading(self) -> np.ndarray | None:
        """Fading: per-PRB fast-fading gains of every link."""
        return self.channel.fading(self.t, self.rng["fading"])

    def _radio(self, rx_mw: np.ndarray, fading: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Metrics: effective SINR (dB), rates (Mbps) and each UAV's share of R_fair."""
        cfg = self.config
        sinr = effective_sinr(rx_mw, fading, self.channel.noise_mw, self.link_weights)
        rates = ue_rates_mbps(sinr, cfg.channel.bandwidth_mhz)
        return sinr_db(sinr), rates, fair_rate_per_uav(rates, cfg.metrics.rate_floor_mbps)

    def _aoa(self, ues: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """AoA: circular mean direction and spread of each UAV's own UEs."""
        return aoa_statistics(self.position, ues, self.aoa_noise_rad, self.rng["measurement"])

    def _observe(self, ue_sinr_db: np.ndarray, aoa: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Observation: encode history, mean SINR and AoA."""
        return self.encoder.encode(self.scaled_history, axis_mean(ue_sinr_db, -1), *aoa)

    def _measure(self, wind: np.ndarray, drift: np.ndarray, moves: np.ndarray) -> WorldStep:
        """Radio, observation and reward at the current positions."""
        ues = self._place_ues()
        ue_sinr_db, rates, share = self._radio(self._link_power(ues), self._fading())
        r_fair = fair_rate_from_shares(share)
        sum_rate = sum_throughput_mbps(rates)
        observation = self._observe(ue_sinr_db, self._aoa(ues))
        return WorldStep(
            t=self.t, truncated=self.t >= self.max_steps, observation=observation,
            reward=self.reward_kind(self.config.reward, r_fair, share, sum_rate),
            uav_position=self.position, uav_position_estimate=self.estimate,
            hotspot_centre=self.batched_tracks[self.t].copy(), ue_position=ues,
            wind=wind, drift=drift, move=moves, ue_sinr_db=ue_sinr_db, ue_rate_mbps=rates, fair_share=share,
            r_fair=r_fair, sum_throughput_mbps=sum_rate,
        )
