"""What a training algorithm is to the rest of uav-marl: `Algorithm`, its registry, and the
pieces off-policy algorithms share (`OffPolicy`, `update_cadence`).

Nothing here imports torch or stable-baselines3: configs, run directories, reports and
``uav-marl --help`` read the algorithms' sections and texts without loading them. An algorithm
names its SB3 class by import path (``"module:Class"``), resolved the first time a model is
built or loaded.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, get_args

from uav_marl.config import ConfigError, Registry
from uav_marl.config.fields import Section

if TYPE_CHECKING:
    from pathlib import Path

    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

    from uav_marl.train.config import TrainConfig
    from uav_marl.train.learners import Learner
    from uav_marl.train.rundir import CheckpointDir, RunDir

Precision = Literal["fp32", "bf16"]
"""Arithmetic of the hidden-to-hidden layers in TD3's and PPO's gradient updates (``td3.precision``,
``ppo.precision``)."""

PRECISIONS: tuple[str, ...] = get_args(Precision)
"""The hidden-layer arithmetics of the flat updates."""

RESERVED_SECTIONS = ("run", "env")
"""Keys of a TrainConfig that are not an algorithm's section."""


@dataclass(frozen=True)
class CostBasis:
    """What the wall-clock of a run grows with, and how much of it a whole run of a config spends.

    Attributes:
        measured: the column of a final evaluation's budget (``final_eval/info.json``) whose rate
            per second of training sets the wall-clock: 'gradient_steps' or 'env_steps'.
        planned: how many of them a whole run of the config makes.
        unit: what they are called ('gradient updates', 'env steps').
    """

    measured: str
    planned: float
    unit: str


class Algorithm:
    """A training algorithm: everything the runner, checkpoints, evaluations, reports and the CLI
    know about it. Register an instance in `ALGORITHMS` under the name ``run.algo`` gives.

    Subclasses set `section` and `model` and implement `build` and `cycle`; the other methods
    have defaults that fit an on-policy algorithm without extra state.

    Attributes:
        section: its hyperparameter section (a frozen `Section` dataclass; its ``section`` is the
            key in a TrainConfig, its fields are the ``--<key>.*`` flags). Every registered
            algorithm's section is part of every TrainConfig.
        model: the SB3 class whose ``load`` reads a saved model, or its import path
            ``"package.module:Class"`` (so that reading configs never loads torch).
        off_policy: whether it keeps a replay buffer (a checkpoint then holds it).
        presets: section overrides per training preset (``{"smoke": {"hidden_units": 32}}``).
        framework: the library that trains it: 'sb3' (the runner's `SB3Learner` on `build`'s model)
            or another whose algorithms override `learner` and `load_model` ('benchmarl').
        acting_parameters: prefixes of the keys of its SB3 policy's state dict that its
            deterministic action reads: what an archive keeps of a finished model
            (`uav_marl.train.acting_policy`); empty: its saved model is kept whole.
    """

    section: ClassVar[type[Section]]
    model: ClassVar[type[BaseAlgorithm] | str]
    off_policy: ClassVar[bool] = False
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {}
    framework: ClassVar[str] = "sb3"
    acting_parameters: ClassVar[tuple[str, ...]] = ()

    @property
    def key(self) -> str:
        """The key of its section in a TrainConfig ('td3')."""
        return self.section.section

    @property
    def title(self) -> str:
        """Its name in messages and reports ('TD3')."""
        return self.key.upper()

    @property
    def model_class(self) -> type[BaseAlgorithm]:
        """The SB3 class that loads a saved model (imported here the first time, when named by path)."""
        if not isinstance(self.model, str):
            return self.model
        module, _, name = self.model.partition(":")
        return getattr(importlib.import_module(module), name)

    def settings(self, config: TrainConfig) -> Any:
        """Its hyperparameter section of `config`."""
        return getattr(config, self.key)

    def build(self, config: TrainConfig, venv: VecEnv) -> BaseAlgorithm:
        """The configured model on `venv`, seeded with ``run.seed``."""
        raise NotImplementedError

    def learner(self, config: TrainConfig, run: RunDir, episodes: int, checkpoint: CheckpointDir | None = None,
                state: dict[str, Any] | None = None) -> Learner:
        """What the trainer drives for a run of `config` in `run`: fresh, or loaded from `checkpoint`
        (its state from `read_checkpoint_state`) after `episodes` training episodes. By default an
        `SB3Learner` on `build`'s model (imported here: torch and SB3 load only when a run trains)."""
        learners = importlib.import_module("uav_marl.train.learners")
        return learners.SB3Learner(config, run, episodes, checkpoint, state)

    def load_model(self, path: Path, config: TrainConfig, data: bytes) -> Any:
        """A run's saved model (`data`, the bytes of `path`, checked already) for prediction: what
        `TrainedPolicy` acts with (``predict``), `gradient_updates` counts and whose
        ``num_timesteps`` are its environment steps. By default SB3's, loaded without unpickling, or
        the acting policy an archive keeps of it (`uav_marl.train.acting_policy`)."""
        acting = importlib.import_module("uav_marl.train.acting_policy")
        if acting.is_acting_policy(path, data):
            return acting.load_acting_policy(path, config, data)
        return importlib.import_module("uav_marl.train.checkpoint").load_model(path, config, data=data)

    def cycle(self, config: TrainConfig, n_envs: int) -> int:
        """Vector steps of one collect-and-train cycle (the runner's chunks are whole episodes and
        whole cycles)."""
        raise NotImplementedError

    def check(self, config: TrainConfig) -> None:
        """Raise a one-line ConfigError for settings that cannot train in this run (its section's
        own ranges are checked by the section)."""

    def gradient_updates(self, model: BaseAlgorithm, config: TrainConfig) -> int:
        """Gradient updates `model` has made (SB3's counter of `train` steps)."""
        return int(model._n_updates)

    def cost_basis(self, config: TrainConfig) -> CostBasis:
        """What a run's wall-clock grows with: by default its environment steps."""
        return CostBasis("env_steps", float(config.total_steps), "env steps")

    def run_settings(self, config: TrainConfig) -> str:
        """Its main settings in a few words (network, batch, cadence), for tables of runs."""
        return ""

    def setting_notes(self, config: TrainConfig) -> tuple[str, ...]:
        """Settings worth naming beside `run_settings` because they differ from its usual ones."""
        return ()

    def warmup_note(self, config: TrainConfig) -> str | None:
        """What acts before learning starts, in words (None: learning starts at once)."""
        return None

    def manifest_entries(self, config: TrainConfig, n_envs: int) -> dict[str, Any]:
        """What a run records about it in its manifest (e.g. the realised update cadence)."""
        return {}

    def prediction_config(self, config: TrainConfig) -> TrainConfig:
        """The config of a model built only to load one for prediction (e.g. without a big buffer)."""
        return config

    def checkpoint_document(self, model: BaseAlgorithm) -> dict[str, Any]:
        """JSON entries a checkpoint's state.json keeps for it, beside the model file."""
        return {}

    def restored_objects(self, document: Mapping[str, Any]) -> dict[str, Any]:
        """Model attributes rebuilt from a checkpoint's state.json (`checkpoint_document`'s entries),
        handed to SB3's ``load`` in place of the pickled ones."""
        return {}

    def loaded(self, model: BaseAlgorithm) -> None:
        """Called on a model just loaded (from a checkpoint or for prediction)."""


class AlgorithmRegistry(Registry[Algorithm]):
    """`Registry` of `Algorithm` instances whose section keys are unique and not 'run' or 'env'."""

    def register(self, name: str, entry: Any = None) -> Any:
        if entry is None:
            return lambda value: self.register(name, value)
        if not isinstance(entry, Algorithm):
            raise TypeError(f"{self.key}: '{name}' must be an Algorithm instance, got {entry!r}")
        taken = {algorithm.key: other for other, algorithm in self.items()}
        if entry.key in RESERVED_SECTIONS or entry.key in taken:
            owner = taken.get(entry.key, "the run config")
            raise ValueError(f"{self.key}: '{name}' has section '{entry.key}', which {owner} has already")
        return super().register(name, entry)


ALGORITHMS: AlgorithmRegistry = AlgorithmRegistry("run.algo")
"""Training algorithms by the name of ``run.algo``."""


def update_cadence(section: Any, n_envs: int, episode_steps: int) -> tuple[int, int]:
    """(train_freq in vector steps, gradient_steps) that realise ``section.update_to_data``.

    Every vector step collects `n_envs` transitions; train_freq is kept a divisor of the
    episode length so that training chunks end on episode boundaries.
    """
    ratio = section.update_to_data
    per_step = ratio * n_envs
    if per_step >= 1.0:
        cadence = 1, round(per_step)
    else:
        wanted = max(1, round(1.0 / per_step))
        cadence = max(d for d in range(1, wanted + 1) if episode_steps % d == 0), 1
    achieved = cadence[1] / (cadence[0] * n_envs)
    if abs(achieved - ratio) > 0.1 * ratio:
        warnings.warn(f"{section.section}.update_to_data = {ratio:g} realised as {achieved:g} "
                      f"({cadence[1]} updates every {cadence[0]} steps of {n_envs} envs)", stacklevel=2)
    return cadence


class OffPolicy(Algorithm):
    """An algorithm with a replay buffer that trains every few vector steps at an update-to-data
    ratio. Its section has ``buffer_size``, ``batch_size``, ``warmup_steps`` (transitions before
    learning starts) and ``update_to_data`` (gradient updates per collected transition)."""

    off_policy = True

    def cadence(self, config: TrainConfig, n_envs: int) -> tuple[int, int]:
        """(train_freq in vector steps, gradient_steps) of this run (`update_cadence`)."""
        return update_cadence(self.settings(config), n_envs, config.env.episode.max_steps)

    def cycle(self, config: TrainConfig, n_envs: int) -> int:
        """Vector steps between training calls (train_freq)."""
        return self.cadence(config, n_envs)[0]

    def check(self, config: TrainConfig) -> None:
        """The buffer holds a batch, and the warm-up ends before the run does."""
        settings, key = self.settings(config), self.key
        if settings.buffer_size < settings.batch_size:
            raise ConfigError(f"{key}.buffer_size: got {settings.buffer_size}; allowed: at least {key}.batch_size = "
                              f"{settings.batch_size} (a batch is drawn from the buffer)")
        if settings.warmup_steps >= config.total_steps:
            raise ConfigError(f"{key}.warmup_steps: got {settings.warmup_steps}; allowed: fewer than the run's "
                              f"{config.total_steps} environment steps, or {self.title} never learns (lower it or "
                              "raise run.episodes)")

    def cost_basis(self, config: TrainConfig) -> CostBasis:
        """Its gradient updates: ``update_to_data`` per transition of the run."""
        return CostBasis("gradient_steps", config.total_steps * self.settings(config).update_to_data,
                         "gradient updates")

    def warmup_note(self, config: TrainConfig) -> str | None:
        return f"warm-up {self.settings(config).warmup_steps} transitions"

    def manifest_entries(self, config: TrainConfig, n_envs: int) -> dict[str, Any]:
        train_freq, gradient_steps = self.cadence(config, n_envs)
        return {"update_cadence": {"train_freq_vector_steps": train_freq, "gradient_steps": gradient_steps,
                                   "update_to_data": gradient_steps / (train_freq * n_envs)}}

    def prediction_config(self, config: TrainConfig) -> TrainConfig:
        """The config with a buffer of one batch (prediction never fills it)."""
        settings = self.settings(config)
        return dataclasses.replace(config, **{self.key: dataclasses.replace(settings,
                                                                            buffer_size=settings.batch_size)})


def algorithm_of(config: TrainConfig) -> Algorithm:
    """The algorithm ``run.algo`` names (a ConfigError listing the registered ones if none)."""
    return ALGORITHMS[config.run.algo]


def build_model(config: TrainConfig, venv: VecEnv) -> BaseAlgorithm:
    """The configured algorithm (``run.algo``) on `venv`, seeded with ``run.seed``."""
    return algorithm_of(config).build(config, venv)


def learn_cadence(config: TrainConfig, n_envs: int) -> int:
    """Vector steps per training chunk: a whole number of episodes and of training cycles."""
    return math.lcm(config.env.episode.max_steps, algorithm_of(config).cycle(config, n_envs))
