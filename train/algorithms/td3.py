"""TD3 as the paper uses it: its hyperparameters, its exploration schedule and what the rest of
uav-marl knows about it (`TD3`). The SB3 side, `PaperTD3`, is in `td3_model`."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

from uav_marl.config.fields import Section, bounded
from uav_marl.train.algorithms.base import OffPolicy, Precision

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

    from uav_marl.train.config import TrainConfig


@dataclass(frozen=True)
class TD3Config(Section):
    """TD3 as the paper describes it (SPEC section 7)."""

    section = "td3"
    learning_rate: float = bounded(3e-4, gt=0.0, le=1.0)
    """Adam learning rate of actor and critics."""
    hidden_layers: int = bounded(3, ge=1, le=8)
    """Hidden layers of actor and critics."""
    hidden_units: int = bounded(256, ge=1, le=4096)
    """Units per hidden layer."""
    buffer_size: int = bounded(1_000_000, ge=1, le=100_000_000)
    """Replay buffer capacity (transitions)."""
    batch_size: int = bounded(256, ge=1, le=65536)
    """Minibatch size."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    n_step_returns: int = bounded(1, ge=1, le=256)
    """Rewards summed into each critic target before bootstrapping (1: the paper's TD3; more
    uses SB3's n-step replay buffer, which spreads reward back faster)."""
    tau: float = bounded(0.005, gt=0.0, le=1.0)
    """Polyak coefficient of the target networks."""
    max_grad_norm: float = bounded(1.0, gt=0.0, le=1e6)
    """Gradient-norm clip applied to actor and critic updates."""
    policy_delay: int = bounded(2, ge=1, le=100)
    """Critic updates per actor (and target) update."""
    target_noise: float = bounded(0.2, ge=0.0, le=10.0)
    """Std of the target-policy smoothing noise."""
    target_noise_clip: float = bounded(0.5, ge=0.0, le=10.0)
    """Clip of the target-policy smoothing noise."""
    exploration_start: float = bounded(0.2, ge=0.0, le=10.0)
    """Initial std of the Gaussian exploration noise."""
    exploration_end: float = bounded(0.05, ge=0.0, le=10.0)
    """Final std of the exploration noise."""
    exploration_decay: Literal["linear", "exponential", "constant"] = "linear"
    """Shape of the decay from exploration_start to exploration_end."""
    exploration_decay_fraction: float = bounded(0.5, gt=0.0, le=1.0)
    """Share of the training steps over which the noise decays (then it stays at the end value)."""
    warmup_steps: int = bounded(10_000, ge=0, le=100_000_000)
    """Transitions of warm-up actions (warmup_policy) before learning starts (N_warm)."""
    warmup_policy: Literal["uniform", "aoa_follow"] = "uniform"
    """What acts during the warm-up: SB3's uniform random actions (the paper), or the aoa_follow
    controller on the agents' own observations plus Gaussian noise of std warmup_noise."""
    warmup_noise: float = bounded(0.3, ge=0.0, le=10.0)
    """Std of the noise on the warm-up controller's actions (action units; clipped to the box)."""
    update_to_data: float = bounded(1.0, gt=0.0, le=64.0)
    """Gradient updates per collected transition; on CPU the updates set the wall-clock."""
    precision: Precision = "fp32"
    """Arithmetic of the gradient updates' hidden-to-hidden layers: 'fp32' as SB3; 'bf16' runs those
    matmuls in bfloat16 (AMX / AVX-512 BF16 CPUs) with float32 weights, optimizer state, losses and
    targets, on the flat update (BENCHMARKS.md has the speed, README Results the learning over seeds)."""
    flat_update: bool = False
    """Run the fp32 update with hand-written gradients over flat parameter buffers (FlatTD3Update) instead
    of SB3's train(): bit for bit the same parameters, faster. 'bf16' always runs on it."""
    fused_optimizer: bool = False
    """Adam as torch's fused kernel (one pass over all parameters of a network) instead of its
    per-tensor loop: the same algorithm, rounded differently."""
    flush_denormal: bool = False
    """Treat subnormal floats as zero during the gradient updates (the CPU's FTZ/DAZ modes, only
    there): Adam's first moments of parameters whose gradients stay zero (dead ReLU units) decay
    through the subnormal range, where arithmetic is many times slower. Only those moments change
    (to zero); the parameters stayed bit for bit the same where measured (BENCHMARKS.md)."""


@dataclass(frozen=True)
class ExplorationSchedule:
    """Std of the exploration noise as a function of the environment step.

    It moves from `start` to `end` over the first `decay_fraction` of `total_steps`
    ('linear' or 'exponential'), then stays at `end`; 'constant' stays at `start`.
    """

    start: float
    end: float
    kind: str
    decay_fraction: float
    total_steps: int

    @classmethod
    def from_config(cls, config: TD3Config, total_steps: int) -> ExplorationSchedule:
        return cls(config.exploration_start, config.exploration_end, config.exploration_decay,
                   config.exploration_decay_fraction, total_steps)

    def __call__(self, step: int) -> float:
        if self.kind == "constant":
            return self.start
        progress = min(1.0, step / max(1.0, self.decay_fraction * self.total_steps))
        if self.kind == "linear" or self.start <= 0.0 or self.end <= 0.0:
            return self.start + (self.end - self.start) * progress
        return self.start * (self.end / self.start) ** progress


class TD3(OffPolicy):
    """The paper's TD3 (`PaperTD3`): off-policy, with a decaying exploration schedule that a
    checkpoint keeps (an extended run keeps the schedule of the budget it started with)."""

    section = TD3Config
    model = "uav_marl.train.algorithms.td3_model:PaperTD3"
    acting_parameters = ("actor.",)  # not actor_target.: only the actor acts
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {
        # The warm-up fills the buffer with aoa_follow's noisy actions instead of uniform ones: better
        # final R_fair over 5 seeds (results/td3_quick_candidates_2, README Results).
        "quick": {"buffer_size": 250_000, "warmup_steps": 8_192, "update_to_data": 0.25,
                  "exploration_decay_fraction": 0.6, "warmup_policy": "aoa_follow"},
        "smoke": {"hidden_layers": 2, "hidden_units": 32, "buffer_size": 2_000, "batch_size": 32,
                  "warmup_steps": 32},
    }

    def build(self, config: TrainConfig, venv: VecEnv) -> BaseAlgorithm:
        return self.model_class.from_config(config, venv)

    def run_settings(self, config: TrainConfig) -> str:
        td3 = self.settings(config)
        return f"{td3.hidden_layers}x{td3.hidden_units}, UTD {td3.update_to_data:g}, batch {td3.batch_size}"

    def setting_notes(self, config: TrainConfig) -> tuple[str, ...]:
        td3 = self.settings(config)
        return ((f"{td3.n_step_returns}-step returns",) if td3.n_step_returns > 1 else ()) + (
            (f"{td3.warmup_policy} warm-up",) if td3.warmup_policy != "uniform" else ())

    def warmup_note(self, config: TrainConfig) -> str | None:
        return f"{super().warmup_note(config)} of {self.settings(config).warmup_policy} actions"

    def checkpoint_document(self, model: BaseAlgorithm) -> dict[str, Any]:
        exploration = model.exploration
        return {"exploration": None if exploration is None else dataclasses.asdict(exploration)}

    def restored_objects(self, document: Mapping[str, Any]) -> dict[str, Any]:
        schedule = document.get("exploration")
        return {} if schedule is None else {"exploration": ExplorationSchedule(**schedule)}

    def loaded(self, model: BaseAlgorithm) -> None:
        """Sets the noise std of the current step, as the uninterrupted run has it."""
        model._apply_exploration()

