"""PPO with the paper's settings: its hyperparameters and what the rest of uav-marl knows about it
(`PPO`). The SB3 side, `PaperPPO`, is in `ppo_model`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from uav_marl.config import ConfigError
from uav_marl.config.fields import Section, bounded
from uav_marl.train.algorithms.base import Algorithm, Precision

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

    from uav_marl.train.config import TrainConfig


@dataclass(frozen=True)
class PPOConfig(Section):
    """PPO with the paper's settings (SPEC section 7); the rest are SB3's defaults."""

    section = "ppo"
    learning_rate: float = bounded(3e-5, gt=0.0, le=1.0)
    """Adam learning rate."""
    hidden_layers: int = bounded(3, ge=1, le=8)
    """Hidden layers of the policy and value networks."""
    hidden_units: int = bounded(256, ge=1, le=4096)
    """Units per hidden layer."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    gae_lambda: float = bounded(0.95, ge=0.0, le=1.0)
    """GAE lambda."""
    n_steps: int = bounded(256, ge=1, le=1_000_000)
    """Rollout length per environment before each update (256 = one episode)."""
    batch_size: int = bounded(256, ge=2, le=1_000_000)
    """Minibatch size (at least 2: advantages are normalised over each minibatch; at most one
    rollout, n_steps x the run's environments)."""
    n_epochs: int = bounded(10, ge=1, le=1000)
    """Passes over each rollout."""
    clip_range: float = bounded(0.2, gt=0.0, le=10.0)
    """PPO ratio clip."""
    ent_coef: float = bounded(0.0, ge=0.0, le=10.0)
    """Entropy bonus."""
    vf_coef: float = bounded(0.5, ge=0.0, le=10.0)
    """Value-loss weight."""
    max_grad_norm: float = bounded(0.5, gt=0.0, le=1e6)
    """Gradient-norm clip."""
    precision: Precision = "fp32"
    """Arithmetic of the minibatch updates' hidden-to-hidden layers: 'fp32' as SB3; 'bf16' runs those
    matmuls in bfloat16 with float32 weights, optimizer state and losses, on the flat update. It pays
    only on CPUs with bf16 matmul units (AMX, AVX-512 BF16); elsewhere it is slower (BENCHMARKS.md)."""
    flat_update: bool = False
    """Run the fp32 update with hand-written gradients through the MLPs over flat parameter buffers
    (FlatPPOUpdate) instead of SB3's train(): bit for bit the same parameters. 'bf16' always runs on it."""
    fused_optimizer: bool = False
    """Adam as torch's fused kernel (one pass over all parameters) instead of its per-tensor loop: the
    same algorithm, rounded differently."""


class PPO(Algorithm):
    """The paper's PPO (`PaperPPO`): on-policy, one rollout of ``ppo.n_steps`` vector steps per update."""

    section = PPOConfig
    model = "uav_marl.train.algorithms.ppo_model:PaperPPO"
    # The policy half of the actor-critic (log_std too, so that a sampled action is the trained one's);
    # not the value network
    acting_parameters = ("features_extractor.", "pi_features_extractor.", "mlp_extractor.policy_net.",
                         "action_net.", "log_std")
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {
        "quick": {"n_steps": 256, "batch_size": 512},
        "smoke": {"hidden_layers": 2, "hidden_units": 32, "n_steps": 16, "batch_size": 32, "n_epochs": 2},
    }

    def build(self, config: TrainConfig, venv: VecEnv) -> BaseAlgorithm:
        return self.model_class.from_config(config, venv)

    def cycle(self, config: TrainConfig, n_envs: int) -> int:
        """Vector steps of one rollout."""
        return self.settings(config).n_steps

    def rollout(self, config: TrainConfig) -> int:
        """Transitions in one rollout: ``ppo.n_steps`` per SB3 environment of the run."""
        return self.settings(config).n_steps * config.run.num_worlds * config.agents_per_world

    def check(self, config: TrainConfig) -> None:
        """A minibatch fits in one rollout (SB3 would train on the whole rollout instead)."""
        ppo, rollout = self.settings(config), self.rollout(config)
        if ppo.batch_size > rollout:
            raise ConfigError(f"ppo.batch_size: got {ppo.batch_size}; allowed: at most one rollout, ppo.n_steps x "
                              f"{rollout // ppo.n_steps} environments = {rollout} transitions (lower it, or raise "
                              "ppo.n_steps or run.num_worlds)")

    def gradient_updates(self, model: BaseAlgorithm, config: TrainConfig) -> int:
        """Minibatch updates (SB3 counts epochs)."""
        rollout = self.settings(config).n_steps * model.n_envs
        return int(model._n_updates) * math.ceil(rollout / self.settings(config).batch_size)

    def run_settings(self, config: TrainConfig) -> str:
        ppo = self.settings(config)
        return f"{ppo.hidden_layers}x{ppo.hidden_units}, n_steps {ppo.n_steps}, batch {ppo.batch_size}"

