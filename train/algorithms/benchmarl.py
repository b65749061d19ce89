"""BenchMARL's CTDE and independent learners as registered training algorithms (the `marl` extra):
``mappo``, ``ippo``, ``maddpg`` and ``masac``, trained by `uav_marl.train.benchmarl_learner`.

A run of one of them is an ordinary run directory (config, manifest, train and eval CSVs with the
same columns, checkpoints, a final model our evaluation rolls out), trained on the native batched
TorchRL env (`uav_marl.torchrl`) through BenchMARL's own algorithm, losses, replay buffers and
collector. The actors are decentralized and parameter-shared (each UAV acts on its own
observation: ``run.mode`` is 'shared'); MAPPO's, MADDPG's and MASAC's critics are centralized on
the global state (`uav_marl.core.state`), IPPO's is per UAV.

Each section holds the experiment settings the run needs (learning rate, network, discount,
minibatches or replay, gradient clip) and every field of BenchMARL's algorithm config under its
own name, so that a study arm overrides them as nested keys (``mappo: {clip_epsilon: 0.1}``).
Where the paper's PPO or TD3 has the same knob, the default is the paper's, so that an arm differs
from the project's PPO/TD3 arms in its algorithm, not in its settings: the learning rates (3e-5 for
the on-policy pair, 3e-4 for the off-policy pair, where BenchMARL has 5e-5 for all), GAE lambda
0.95 (BenchMARL 0.9), the value-loss weight 0.5 (1.0), ten passes over each rollout, the gradient
clip (0.5 on-policy, 1.0 off-policy; BenchMARL 5), TD3's buffer, batch, warm-up, Polyak
coefficient and update-to-data ratio. A frame (one world step: every UAV's transition) is counted
as the centralized TD3 and PPO arms count a transition, so on the quick preset MADDPG and MASAC
make the 61,440 updates of 256 joint transitions that centralized TD3 makes (shared TD3 makes as
many, of 256 single-UAV transitions, at a third of the ratio per UAV transition) and MAPPO and
IPPO the 40 minibatch updates of 512 frames per rollout of centralized PPO (shared PPO: 40 of
1,536 single-UAV transitions). The rest are BenchMARL's defaults: its MLPs (Tanh), Adam eps 1e-6, MADDPG's
exploration noise (0.8 -> 0.01 over a third of the run), MASAC's entropy tuning.

The modules named here import no torch or BenchMARL: reading a config never loads them.
"""

from __future__ import annotations

import importlib
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

from uav_marl.config import ConfigError
from uav_marl.config.fields import Section, bounded
from uav_marl.train.algorithms.base import Algorithm, CostBasis

if TYPE_CHECKING:
    from pathlib import Path

    from uav_marl.train.config import TrainConfig
    from uav_marl.train.learners import Learner
    from uav_marl.train.rundir import CheckpointDir, RunDir

LossName = Literal["l1", "l2", "smooth_l1"]
"""TorchRL's value-loss names."""


@dataclass(frozen=True)
class BenchMARLSection(Section):
    """The settings every BenchMARL algorithm here has (not registered itself)."""

    hidden_layers: int = bounded(3, ge=1, le=8)
    """Hidden layers of actor and critics (BenchMARL's MLP, Tanh)."""
    hidden_units: int = bounded(256, ge=1, le=4096)
    """Units per hidden layer."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    share_param_critic: bool = True
    """One critic for all UAVs (BenchMARL's)."""


@dataclass(frozen=True)
class BenchMARLOnPolicySection(BenchMARLSection):
    """The settings MAPPO and IPPO share (not registered itself)."""

    learning_rate: float = bounded(3e-5, gt=0.0, le=1.0)
    """Adam learning rate of actor and critic (the paper's PPO's; BenchMARL's default is 5e-5)."""
    n_steps: int = bounded(256, ge=1, le=1_000_000)
    """Vector steps per rollout: a rollout is n_steps x run.num_worlds frames (world steps)."""
    minibatch_size: int = bounded(256, ge=2, le=1_000_000)
    """Frames (world steps, every UAV's transition of one step) per minibatch."""
    n_epochs: int = bounded(10, ge=1, le=1000)
    """Passes over each rollout (BenchMARL's on_policy_n_minibatch_iters)."""
    max_grad_norm: float = bounded(0.5, gt=0.0, le=1e6)
    """Gradient-norm clip (BenchMARL's clip_grad_val with clip_grad_norm; its default is 5)."""
    clip_epsilon: float = bounded(0.2, gt=0.0, le=10.0)
    """PPO ratio clip."""
    entropy_coef: float = bounded(0.0, ge=0.0, le=10.0)
    """Entropy bonus."""
    critic_coef: float = bounded(0.5, ge=0.0, le=10.0)
    """Value-loss weight (the paper's PPO's vf_coef; BenchMARL's default is 1.0)."""
    loss_critic_type: LossName = "l2"
    """Value loss."""
    lmbda: float = bounded(0.95, ge=0.0, le=1.0)
    """GAE lambda (the paper's PPO's; BenchMARL's default is 0.9)."""
    scale_mapping: str = "biased_softplus_1.0"
    """How the actor's scale output becomes a standard deviation (TorchRL's mappings)."""
    use_tanh_normal: bool = True
    """A tanh-squashed normal policy (actions within [-1, 1])."""
    minibatch_advantage: bool = False
    """Compute advantages per minibatch instead of per rollout."""


@dataclass(frozen=True)
class MAPPOConfig(BenchMARLOnPolicySection):
    """MAPPO (BenchMARL): PPO with parameter-shared actors and a critic on the global state."""

    section = "mappo"


@dataclass(frozen=True)
class IPPOConfig(BenchMARLOnPolicySection):
    """IPPO (BenchMARL): PPO with parameter-shared actors and critics on each UAV's own observation."""

    section = "ippo"


@dataclass(frozen=True)
class BenchMARLOffPolicySection(BenchMARLSection):
    """The settings MADDPG and MASAC share (not registered itself)."""

    learning_rate: float = bounded(3e-4, gt=0.0, le=1.0)
    """Adam learning rate of actor and critics (the paper's TD3's; BenchMARL's default is 5e-5)."""
    buffer_size: int = bounded(1_000_000, ge=1, le=100_000_000)
    """Replay capacity in frames (world steps)."""
    batch_size: int = bounded(256, ge=1, le=65536)
    """Frames per gradient update."""
    update_to_data: float = bounded(1.0, gt=0.0, le=64.0)
    """Gradient updates per collected frame (a frame is one world step, every UAV's transition)."""
    warmup_steps: int = bounded(10_000, ge=0, le=100_000_000)
    """Frames of uniform random actions at the start (BenchMARL's off_policy_init_random_frames);
    BenchMARL trains from its first batch on, unlike SB3, which waits for them."""
    tau: float = bounded(0.005, gt=0.0, le=1.0)
    """Polyak coefficient of the target networks."""
    max_grad_norm: float = bounded(1.0, gt=0.0, le=1e6)
    """Gradient-norm clip (TD3's; BenchMARL's default is 5)."""
    loss_function: LossName = "l2"
    """Critic loss."""


@dataclass(frozen=True)
class MADDPGConfig(BenchMARLOffPolicySection):
    """MADDPG (BenchMARL): deterministic parameter-shared actors, a critic on the global state and
    every UAV's action."""

    section = "maddpg"
    delay_value: bool = True
    """Target critic."""
    use_tanh_mapping: bool = True
    """Squash the actor's output with tanh."""
    exploration_start: float = bounded(0.8, ge=0.0, le=10.0)
    """Initial std of the Gaussian exploration noise (BenchMARL's exploration_eps_init)."""
    exploration_end: float = bounded(0.01, ge=0.0, le=10.0)
    """Final std (exploration_eps_end)."""
    exploration_decay_fraction: float = bounded(1 / 3, gt=0.0, le=1.0)
    """Share of the run's frames over which the noise anneals (BenchMARL's default is a third)."""


@dataclass(frozen=True)
class MASACConfig(BenchMARLOffPolicySection):
    """MASAC (BenchMARL): SAC with parameter-shared actors and critics on the global state and every
    UAV's action."""

    section = "masac"
    num_qvalue_nets: int = bounded(2, ge=1, le=16)
    """Q networks (the minimum is the target)."""
    delay_qvalue: bool = True
    """Target Q networks."""
    target_entropy: float | Literal["auto"] = "auto"
    """Entropy target ('auto': minus the action dimension)."""
    discrete_target_entropy_weight: float = bounded(0.2, ge=0.0, le=10.0)
    """Discrete actions only (BenchMARL's field; this task's actions are continuous)."""
    alpha_init: float = bounded(1.0, gt=0.0, le=1e6)
    """Initial entropy coefficient."""
    min_alpha: float | None = bounded(None, ge=0.0)
    """Lower clamp of the entropy coefficient (None: none)."""
    max_alpha: float | None = bounded(None, gt=0.0)
    """Upper clamp (None: none)."""
    fixed_alpha: bool = False
    """Keep alpha at alpha_init."""
    scale_mapping: str = "biased_softplus_1.0"
    """How the actor's scale output becomes a standard deviation."""
    use_tanh_normal: bool = True
    """A tanh-squashed normal policy."""
    coupled_discrete_values: bool = True
    """Discrete actions only (BenchMARL's field)."""


EXPERIMENT_FIELDS = ("learning_rate", "hidden_layers", "hidden_units", "gamma", "n_steps", "minibatch_size",
                     "n_epochs", "max_grad_norm", "buffer_size", "batch_size", "update_to_data", "warmup_steps", "tau",
                     "exploration_start", "exploration_end", "exploration_decay_fraction")
"""Section fields that set BenchMARL's experiment or model config; every other field is a field of
BenchMARL's algorithm config of the same name."""


class BenchMARLAlgorithm(Algorithm):
    """A BenchMARL algorithm (`benchmarl_name`), trained by `BenchMARLLearner` (see the module docstring)."""

    framework = "benchmarl"
    model = "uav_marl.train.benchmarl_learner:BenchMARLModel"
    benchmarl_name: ClassVar[str]

    def algorithm_fields(self, config: TrainConfig) -> dict[str, Any]:
        """The section's fields of BenchMARL's algorithm config, by BenchMARL's names."""
        settings = self.settings(config)
        return {name: getattr(settings, name) for name in settings.__dataclass_fields__
                if name not in EXPERIMENT_FIELDS}

    def frames_per_batch(self, config: TrainConfig) -> int:
        """Frames (world steps) BenchMARL collects per iteration."""
        return self.cycle(config, config.run.num_worlds) * config.run.num_worlds

    def optimizer_steps(self, config: TrainConfig) -> int:
        """Gradient updates per iteration (per agent group; this task has one, ``uav``)."""
        raise NotImplementedError

    def check(self, config: TrainConfig) -> None:
        """Decentralized actors on the native batched core."""
        if config.run.mode != "shared":
            raise ConfigError(f"run.mode: got {config.run.mode!r}; allowed: 'shared' for {self.title} (BenchMARL's "
                              "parameter-shared actors, one per UAV; give run.mode shared)")
        if config.run.vec_env != "native":
            raise ConfigError(f"run.vec_env: got {config.run.vec_env!r}; allowed: 'native' for {self.title} (it trains "
                              "on the TorchRL env over the native batched core)")

    def learner(self, config: TrainConfig, run: RunDir, episodes: int, checkpoint: CheckpointDir | None = None,
                state: dict[str, Any] | None = None) -> Learner:
        return self._learner_module().BenchMARLLearner(config, run, episodes, checkpoint, state)

    def load_model(self, path: Path, config: TrainConfig, data: bytes) -> Any:
        return self._learner_module().BenchMARLModel.load(path, config, data)

    def _learner_module(self) -> Any:
        """`uav_marl.train.benchmarl_learner` (torch, TorchRL, BenchMARL), or a ConfigError naming the extra."""
        try:
            return importlib.import_module("uav_marl.train.benchmarl_learner")
        except ModuleNotFoundError as err:
            if err.name is None or err.name.split(".")[0] not in ("benchmarl", "torchrl", "tensordict"):
                raise
            raise ConfigError(f"run.algo {self.key!r}: needs the marl extra ({err.name} is not installed): "
                              "pip install -c constraints.txt '.[marl]' && pip install --no-deps -c constraints.txt "
                              "benchmarl") from None

    def gradient_updates(self, model: Any, config: TrainConfig) -> int:
        """Optimizer steps of the actor-critic update (one per minibatch, every loss stepped)."""
        return int(model.gradient_updates)

    def manifest_entries(self, config: TrainConfig, n_envs: int) -> dict[str, Any]:
        return {"benchmarl": {"algorithm": self.benchmarl_name, "frames_per_batch": self.frames_per_batch(config),
                              "optimizer_steps_per_batch": self.optimizer_steps(config)}}


class BenchMARLOnPolicy(BenchMARLAlgorithm):
    """MAPPO or IPPO: a rollout of ``n_steps`` vector steps per update, ``n_epochs`` passes over it."""

    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {
        "quick": {"minibatch_size": 512},  # the comparison's PPO minibatch, per world step
        "smoke": {"hidden_layers": 2, "hidden_units": 32, "n_steps": 16, "minibatch_size": 16, "n_epochs": 2},
    }

    def cycle(self, config: TrainConfig, n_envs: int) -> int:
        return self.settings(config).n_steps

    def optimizer_steps(self, config: TrainConfig) -> int:
        settings = self.settings(config)
        return settings.n_epochs * math.ceil(self.frames_per_batch(config) / settings.minibatch_size)

    def check(self, config: TrainConfig) -> None:
        super().check(config)
        settings, key = self.settings(config), self.key
        if settings.minibatch_size > self.frames_per_batch(config):
            raise ConfigError(f"{key}.minibatch_size: got {settings.minibatch_size}; allowed: at most one rollout, "
                              f"{key}.n_steps x run.num_worlds = {self.frames_per_batch(config)} frames")

    def run_settings(self, config: TrainConfig) -> str:
        s = self.settings(config)
        return f"{s.hidden_layers}x{s.hidden_units}, n_steps {s.n_steps}, minibatch {s.minibatch_size} frames"


class BenchMARLOffPolicy(BenchMARLAlgorithm):
    """MADDPG or MASAC: one episode round per iteration, ``update_to_data`` updates per frame."""

    off_policy = True
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {
        # centralized TD3's quick settings, counted per frame as it counts per (joint) transition
        "quick": {"buffer_size": 250_000, "warmup_steps": 8_192, "update_to_data": 0.25},
        "smoke": {"hidden_layers": 2, "hidden_units": 32, "buffer_size": 2_000, "batch_size": 32, "warmup_steps": 32},
    }

    def cycle(self, config: TrainConfig, n_envs: int) -> int:
        """An iteration collects one episode of every world."""
        return config.env.episode.max_steps

    def optimizer_steps(self, config: TrainConfig) -> int:
        return max(1, round(self.settings(config).update_to_data * self.frames_per_batch(config)))

    def check(self, config: TrainConfig) -> None:
        """The buffer holds a batch, the warm-up ends before the run does, the noise decreases,
        alpha's clamps are in order, and the update ratio is realised within 10% (else a warning)."""
        super().check(config)
        settings, key = self.settings(config), self.key
        if settings.buffer_size < settings.batch_size:
            raise ConfigError(f"{key}.buffer_size: got {settings.buffer_size}; allowed: at least {key}.batch_size = "
                              f"{settings.batch_size}")
        frames = config.rounds * config.run.num_worlds * config.env.episode.max_steps
        if settings.warmup_steps >= frames:
            raise ConfigError(f"{key}.warmup_steps: got {settings.warmup_steps}; allowed: fewer than the run's "
                              f"{frames} frames, or every action is random (lower it or raise run.episodes)")
        if getattr(settings, "exploration_end", 0.0) > getattr(settings, "exploration_start", 0.0):
            raise ConfigError(f"{key}.exploration_end: got {settings.exploration_end:g}; allowed: at most "
                              f"{key}.exploration_start = {settings.exploration_start:g} (the noise anneals down)")
        low, high = getattr(settings, "min_alpha", None), getattr(settings, "max_alpha", None)
        if low is not None and high is not None and low > high:
            raise ConfigError(f"{key}.min_alpha: got {low:g}; allowed: at most {key}.max_alpha = {high:g}")
        achieved = self.optimizer_steps(config) / self.frames_per_batch(config)
        if abs(achieved - settings.update_to_data) > 0.1 * settings.update_to_data:
            warnings.warn(f"{key}.update_to_data = {settings.update_to_data:g} realised as {achieved:g} "
                          f"({self.optimizer_steps(config)} updates per batch of {self.frames_per_batch(config)} "
                          "frames)", stacklevel=2)

    def cost_basis(self, config: TrainConfig) -> CostBasis:
        frames = config.rounds * config.run.num_worlds * config.env.episode.max_steps
        return CostBasis("gradient_steps", frames / self.frames_per_batch(config) * self.optimizer_steps(config),
                         "gradient updates")

    def warmup_note(self, config: TrainConfig) -> str | None:
        return (f"{self.settings(config).warmup_steps} frames of uniform random actions (TorchRL rounds them up to "
                "whole batches)")

    def run_settings(self, config: TrainConfig) -> str:
        s = self.settings(config)
        return f"{s.hidden_layers}x{s.hidden_units}, batch {s.batch_size} frames, {s.update_to_data:g} updates/frame"


class MAPPO(BenchMARLOnPolicy):
    section = MAPPOConfig
    benchmarl_name = "mappo"
    title = "MAPPO"


class IPPO(BenchMARLOnPolicy):
    section = IPPOConfig
    benchmarl_name = "ippo"
    title = "IPPO"


class MADDPG(BenchMARLOffPolicy):
    section = MADDPGConfig
    benchmarl_name = "maddpg"
    title = "MADDPG"


class MASAC(BenchMARLOffPolicy):
    section = MASACConfig
    benchmarl_name = "masac"
    title = "MASAC"
