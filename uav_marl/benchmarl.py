"""A BenchMARL task on the native batched TorchRL env (the `marl` extra; see examples/benchmarl_mappo.py).

``uav_task(wind="paper", channel="uma", gps_denied=False)`` is a BenchMARL `TaskClass` whose
environments are `uav_marl.torchrl.UAVTorchRLEnv`: BenchMARL's ``num_envs`` copies are the B
worlds of one vectorized env (not a SerialEnv of ParallelEnvs, which BenchMARL would seed alike,
and which steps several times slower: BENCHMARKS.md, "TorchRL env"). The centralized critics
(MAPPO, MADDPG, MASAC) get the global state (`uav_marl.core.state`) through `state_spec`; the
actors see each UAV's observation. The group ``"uav"``'s info (R_fair, sum throughput, each UAV's
share) is logged by BenchMARL as ``collection/uav/info/*``.

The task parameters (`UAVTaskConfig`, BenchMARL's task config) are the project's config in a few
names: the wind preset, the channel model, GPS denial (dead-reckoned positions in the
observation), the episode length, the env's seeding, and any further `make_config` overrides.
`BENCHMARL_ALGORITHMS` holds BenchMARL's algorithms for continuous actions by name (``mappo``,
``ippo``, ``maddpg``, ``iddpg``, ``masac``, ``isac``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from benchmarl.algorithms import AlgorithmConfig, algorithm_config_registry
from benchmarl.environments import TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from uav_marl.config import ConfigError, EnvConfig, Registry, did_you_mean, make_config
from uav_marl.torchrl import GROUP, SEEDINGS, UAVTorchRLEnv

BENCHMARL_ALGORITHMS: Registry[type[AlgorithmConfig]] = Registry("algo")
"""BenchMARL's algorithm configs that support continuous actions, by BenchMARL's names."""
for _name, _config in algorithm_config_registry.items():
    if _config.supports_continuous_actions():
        BENCHMARL_ALGORITHMS.register(_name, _config)
del _name, _config


def algorithm_config(name: str) -> AlgorithmConfig:
    """BenchMARL's default config (its YAML) of algorithm `name`.

    Raises:
        ConfigError: for a name not in `BENCHMARL_ALGORITHMS`, listing the allowed ones.
    """
    return BENCHMARL_ALGORITHMS[name].get_from_yaml()


@dataclass(frozen=True)
class UAVTaskConfig:
    """The task's parameters: the project's env config in the names a MARL user varies."""

    wind: str = "paper"
    """A wind preset (`uav_marl.config.WIND_PRESETS`): 'none', 'constant', 'shear', 'gust', 'turbulence', 'paper'."""
    channel: str = "uma"
    """``channel.model``: 'uma' (TR 36.814) or 'uma_av' (TR 36.777, the UAV as the aerial end)."""
    gps_denied: bool = False
    """Dead-reckoned positions in the observation (``observation.position_source='dead_reckoning'``)."""
    max_steps: int = 256
    """``episode.max_steps``: the episode length (BenchMARL's evaluation rollouts are one episode)."""
    seeding: str = "batch"
    """The env's seeding (`uav_marl.torchrl`), both one batched World: 'batch' (one generator per concern for
    every copy) or 'per_world' (copy b draws what ParallelEnv(seed + b) draws, at about 1.3x the step's cost)."""
    overrides: Mapping[str, Any] = field(default_factory=dict)
    """Further `make_config` overrides, e.g. ``{"channel.fading_sampler": "trace"}``."""

    def env_config(self) -> EnvConfig:
        """The `EnvConfig` these parameters select.

        Raises:
            ConfigError: for an unknown preset, model, seeding or override.
        """
        if self.seeding not in SEEDINGS:
            raise ConfigError(f"seeding: got {self.seeding!r}; allowed: {', '.join(SEEDINGS)}"
                              f"{did_you_mean(str(self.seeding), SEEDINGS)}")
        position = {"observation.position_source": "dead_reckoning"} if self.gps_denied else {}
        return make_config(None, wind=self.wind, **{"channel.model": self.channel, "episode.max_steps": self.max_steps,
                                                    **position, **dict(self.overrides)})


class UAVTask(TaskClass):
    """BenchMARL's `TaskClass` for the UAV-BS simulator (see the module docstring).

    Args:
        name: the task's name in BenchMARL's run names.
        config: the fields of `UAVTaskConfig` (missing ones take its defaults).
        env_config: a whole `EnvConfig` in place of the parameters' few names (a training run's;
            `config` may then give only ``seeding``).
        record_episodes: the envs keep each finished episode's means (`UAVTorchRLEnv.pop_episode_metrics`).

    Raises:
        ConfigError: for an unknown parameter or a value the env config refuses.
    """

    def __init__(self, name: str = "uavbs", config: Mapping[str, Any] | None = None,
                 env_config: EnvConfig | None = None, record_episodes: bool = False) -> None:
        config = dict(config or {})
        names = [f.name for f in dataclasses.fields(UAVTaskConfig)] if env_config is None else ["seeding"]
        unknown = [key for key in config if key not in names]
        if unknown:
            raise ConfigError(f"task parameters: unknown {unknown}; allowed: {', '.join(names)}"
                              f"{did_you_mean(str(unknown[0]), names)}")
        if env_config is not None:
            config["max_steps"] = env_config.episode.max_steps
        self.parameters = UAVTaskConfig(**config)
        self.env_config = self.parameters.env_config() if env_config is None else env_config
        self.record_episodes = record_episodes
        super().__init__(name, dataclasses.asdict(self.parameters))

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ConfigError("actions: the UAV-BS task has continuous actions only (pick an algorithm of "
                              f"{', '.join(BENCHMARL_ALGORITHMS)})")
        return functools.partial(UAVTorchRLEnv, self.env_config, num_worlds=num_envs, seeding=self.parameters.seeding,
                                 seed=seed, device=device, record_episodes=self.record_episodes)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return self.env_config.episode.max_steps

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[GROUP, "info"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[GROUP, "observation"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "uav_marl"


def uav_task(**parameters: Any) -> UAVTask:
    """The UAV-BS task with `UAVTaskConfig` parameters, e.g. ``uav_task(wind="gust", gps_denied=True)``."""
    return UAVTask(config=parameters)
