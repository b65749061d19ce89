"""The SB3 side of the paper's TD3 (SPEC section 8): `PaperTD3`, built on stable-baselines3's TD3
by subclassing. `uav_marl.train.algorithms.td3` is the rest of what uav-marl knows about TD3.

SB3's TD3 lacks two things the paper has:

- gradient-norm clipping: `ClippedAdam` clips the global norm of its parameters' gradients
  before every step and is handed to SB3 as the policy's optimizer class, so actor and critic
  updates are clipped without touching SB3's training loop;
- decaying exploration noise: `PaperTD3` sets the std of `ScheduledNormalNoise` from an
  `ExplorationSchedule` after every environment step.

Beyond the paper, ``td3.warmup_policy = "aoa_follow"`` fills the replay buffer during the warm-up
with a controller's noisy actions instead of uniform ones (`ControllerWarmup`).

`PaperTD3` also has a faster gradient update, `FlatTD3Update` (hand-written gradients over flat
parameter buffers, bit for bit SB3's update): ``td3.flat_update`` runs it in float32,
``td3.precision = "bf16"`` with bfloat16 hidden layers; ``td3.fused_optimizer`` hands Adam
``fused=True``; ``td3.flush_denormal`` flushes subnormal floats to zero while it runs.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.td3.policies import TD3Policy

from uav_marl.config import EnvConfig
from uav_marl.controllers import AoAFollow
from uav_marl.core.observation import ObservationEncoder
from uav_marl.train.algorithms.base import PRECISIONS, update_cadence
from uav_marl.train.algorithms.td3 import ExplorationSchedule
from uav_marl.train.config import TrainConfig
from uav_marl.train.flat_update import HIDDEN_DTYPES, FlatTD3Update


class ClippedAdam(torch.optim.Adam):
    """Adam that clips the global gradient norm of all its parameters to `max_grad_norm` first.

    `last_grad_norm` keeps the norm before clipping (for logging and tests).
    """

    def __init__(self, params: Any, max_grad_norm: float = 1.0, **kwargs: Any) -> None:
        super().__init__(params, **kwargs)
        self.max_grad_norm = max_grad_norm
        self.last_grad_norm = math.nan

    def step(self, closure: Any = None) -> Any:
        grads = [p for group in self.param_groups for p in group["params"] if p.grad is not None]
        self.last_grad_norm = float(torch.nn.utils.clip_grad_norm_(grads, self.max_grad_norm))
        return super().step(closure)


class ScheduledNormalNoise(ActionNoise):
    """Zero-mean Gaussian action noise whose std `sigma` the algorithm sets.

    Like SB3's NormalActionNoise it draws from numpy's global generator (seeded by SB3), so
    the per-environment copies SB3 makes for a VecEnv draw different noise.
    """

    def __init__(self, size: int, sigma: float) -> None:
        super().__init__()
        self.size = size
        self.sigma = sigma

    def __call__(self) -> np.ndarray:
        return np.random.normal(0.0, self.sigma, self.size).astype(np.float32)


def draw_noise(action_noise: ActionNoise) -> np.ndarray:
    """``action_noise()``, in one draw when it is SB3's VectorizedActionNoise over copies of one
    `ScheduledNormalNoise` at one std (as the schedule sets them): numpy's legacy normal draws value
    after value from one stream, so one (n, size) draw gives the n draws' numbers, and leaves the
    generator as they do."""
    noises = action_noise.noises if isinstance(action_noise, VectorizedActionNoise) else ()
    if (noises and all(type(noise) is ScheduledNormalNoise for noise in noises)
            and len({(noise.sigma, noise.size) for noise in noises}) == 1):
        return np.random.normal(0.0, noises[0].sigma, (len(noises), noises[0].size)).astype(np.float32)
    return action_noise()


class ControllerWarmup:
    """Warm-up actions of the aoa_follow controller plus Gaussian noise, from the VecEnv's
    observations alone (every layout concatenates the UAVs' observations in agent order).

    Args:
        env: the environment config (the controller's tables, the observation layout).
        noise: std of the Gaussian noise on the actions.
    """

    def __init__(self, env: EnvConfig, noise: float) -> None:
        self.controller = AoAFollow(env)
        self.obs_dim = ObservationEncoder(env).dim
        self.noise = noise

    def __call__(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Actions (n_envs, action_dim) for observations (n_envs, obs_dim * UAVs per env)."""
        n_envs = observations.shape[0]
        actions = self.controller.act_on(observations.reshape(n_envs, -1, self.obs_dim)).reshape(n_envs, -1)
        return actions + rng.normal(0.0, self.noise, actions.shape)


SUBNORMAL = 1e-310
"""A subnormal double (the smallest normal one is about 2.2e-308)."""


def flushes_denormals() -> bool:
    """Whether this thread's CPU now flushes subnormal floats to zero (torch has no getter): the
    mode is the thread's floating-point unit's, so Python's own float arithmetic flushes too, and a
    subnormal times one is zero (checked with no tensor: two ATen calls at every update cost more)."""
    return SUBNORMAL * 1.0 == 0.0


@contextlib.contextmanager
def denormals_flushed(enabled: bool) -> Iterator[None]:
    """Flush subnormal floats to zero (FTZ/DAZ) inside the block when `enabled`, then restore the
    thread's mode: it is per thread and global to it, so the environment's numpy must not see it."""
    if not enabled or flushes_denormals():
        yield
        return
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class PaperTD3Policy(TD3Policy):
    """SB3's TD3 policy, whose switch to training or evaluation mode does nothing when the policy is
    in that mode already: SB3 switches before every vector step and every prediction, each time
    walking every module of the actor and the critics (which only this switch puts in a mode)."""

    def set_training_mode(self, mode: bool) -> None:
        if mode != self.training:
            super().set_training_mode(mode)


class PaperTD3(TD3):
    """SB3's TD3 with the paper's decaying exploration noise (clipping comes from ClippedAdam).

    Args:
        exploration: the noise schedule (None: the action noise keeps its std).
        precision: the hidden layers' arithmetic, 'fp32' or 'bf16' (which runs on `FlatTD3Update`).
        flat_update: train 'fp32' with `FlatTD3Update` instead of SB3's ``train``.
        flush_denormal: flush subnormal floats to zero during the gradient updates.
        warmup: the actions during the warm-up (None: SB3's uniform ones).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**TD3.policy_aliases, "MlpPolicy": PaperTD3Policy}

    def __init__(self, *args: Any, exploration: ExplorationSchedule | None = None, precision: str = "fp32",
                 flat_update: bool = False, flush_denormal: bool = False, warmup: ControllerWarmup | None = None,
                 **kwargs: Any) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision: got {precision!r}; allowed: {', '.join(PRECISIONS)}")
        self.exploration = exploration
        self.precision = precision
        self.flat_update = flat_update
        self.flush_denormal = flush_denormal
        self.warmup = warmup
        self._flat_update: FlatTD3Update | None = None
        super().__init__(*args, **kwargs)
        self._apply_exploration()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_flat_update"]

    @classmethod
    def from_config(cls, config: TrainConfig, venv: VecEnv) -> PaperTD3:
        """The paper's TD3 of `config` (with `ClippedAdam` and the exploration schedule) on `venv`,
        seeded with ``run.seed``."""
        run, td3 = config.run, config.td3
        train_freq, gradient_steps = update_cadence(td3, venv.num_envs, config.env.episode.max_steps)
        # The n-step buffer is named here, not through `n_steps`, so that a saved model reloads
        # with the same buffer (SB3 warns when both are set, as they are after a load).
        n_step = td3.n_step_returns > 1
        return cls(
            "MlpPolicy", venv, learning_rate=td3.learning_rate, buffer_size=td3.buffer_size,
            learning_starts=td3.warmup_steps, batch_size=td3.batch_size, tau=td3.tau, gamma=td3.gamma,
            replay_buffer_class=NStepReplayBuffer if n_step else None,
            replay_buffer_kwargs={"n_steps": td3.n_step_returns, "gamma": td3.gamma} if n_step else None,
            train_freq=(train_freq, "step"), gradient_steps=gradient_steps,
            action_noise=ScheduledNormalNoise(venv.action_space.shape[0], td3.exploration_start),
            policy_delay=td3.policy_delay, target_policy_noise=td3.target_noise,
            target_noise_clip=td3.target_noise_clip,
            policy_kwargs={"net_arch": [td3.hidden_units] * td3.hidden_layers, "optimizer_class": ClippedAdam,
                           "optimizer_kwargs": {"max_grad_norm": td3.max_grad_norm,
                                                **({"fused": True} if td3.fused_optimizer else {})}},
            exploration=ExplorationSchedule.from_config(td3, config.total_steps), precision=td3.precision,
            flat_update=td3.flat_update, flush_denormal=td3.flush_denormal,
            warmup=ControllerWarmup(config.env, td3.warmup_noise) if td3.warmup_policy == "aoa_follow" else None,
            seed=run.seed, device="cpu", verbose=0,
        )

    def _sample_action(self, learning_starts: int, action_noise: ActionNoise | None = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(action for the env, action for the replay buffer): SB3's, with the actor called directly.

        During the warm-up, SB3's uniform actions or the warm-up controller's. After it, what SB3's
        ``_sample_action`` computes from ``predict``: the actor's output unscaled to the action
        space, scaled back, plus the noise, clipped, and unscaled for the env.
        """
        if self.num_timesteps < learning_starts:
            if self.warmup is None:
                return super()._sample_action(learning_starts, action_noise, n_envs)
            # The noise comes from the action space's generator, as SB3's uniform warm-up draws do
            # (so a checkpoint's random state covers it).
            actions = self.warmup(self._last_obs, self.action_space.np_random)
            actions = np.clip(actions, self.action_space.low, self.action_space.high).astype(np.float32)
            return actions, self.policy.scale_action(actions)
        scaled = self.policy.scale_action(self.policy.unscale_action(self.actor_output(self._last_obs)))
        if action_noise is not None:
            scaled = np.clip(scaled + draw_noise(action_noise), -1, 1)
        return self.policy.unscale_action(scaled), scaled

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``; a batch of flat observations (what evaluation hands it) goes straight to
        `actor_output` and is unscaled as SB3's is, the same numbers without its per-call work."""
        if (isinstance(observation, np.ndarray) and observation.ndim == 2
                and observation.shape[1:] == self.observation_space.shape):
            return self.policy.unscale_action(self.actor_output(observation)), state
        return super().predict(observation, state, episode_start, deterministic)

    def actor_output(self, observations: np.ndarray) -> np.ndarray:
        """The actor's output (in [-1, 1]) for a batch of observations, with the float ops of SB3's
        ``predict``: ``Actor.forward`` on them as a tensor, its layers' ``forward`` called in turn,
        without predict's per-call conversions, checks and train-mode switch (the actor has no
        layer that acts differently in training) or the module-call machinery (no hooks here)."""
        with torch.inference_mode():
            observations = torch.as_tensor(np.ascontiguousarray(observations))  # as predict's copy is laid out
            x = self.actor.extract_features(observations, self.actor.features_extractor)
            for layer in self.actor.mu:
                x = layer.forward(x)
            return x.numpy().reshape((-1, *self.action_space.shape))

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's TD3 update, or the same update through `FlatTD3Update` (replay sampling and
        smoothing noise drawn as SB3 draws them); with `flush_denormal`, subnormals flushed."""
        with denormals_flushed(self.flush_denormal):
            self._train(gradient_steps, batch_size)

    def _train(self, gradient_steps: int, batch_size: int) -> None:
        if self.precision == "fp32" and not self.flat_update:
            super().train(gradient_steps, batch_size)
            return
        update = self._flat_update
        if update is None or update.policy is not self.policy or not update.is_current():
            update = self._flat_update = FlatTD3Update(self.policy, HIDDEN_DTYPES[self.precision])
        update.refresh_if_changed()  # e.g. set_parameters() loaded weights in place
        # No switch to training mode (SB3's walks every module, at every call): the flat update
        # does not run the modules, and none of them acts differently in training anyway.
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        critic_losses, actor_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma
            smoothing = data.actions.clone().normal_(0, self.target_policy_noise)
            smoothing = smoothing.clamp(-self.target_noise_clip, self.target_noise_clip)
            critic_losses.append(update.critic_step(data.observations, data.actions, data.next_observations,
                                                    data.rewards, (1 - data.dones) * discounts, smoothing))
            if self._n_updates % self.policy_delay == 0:
                actor_losses.append(update.actor_step(data.observations))
                update.polyak(self.tau)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", torch.stack(actor_losses).mean().item())
        if critic_losses:
            self.logger.record("train/critic_loss", torch.stack(critic_losses).mean().item())

    @property
    def gradient_updates(self) -> int:
        """Critic updates made so far (SB3 counts them in a private field)."""
        return int(self._n_updates)

    @property
    def exploration_sigma(self) -> float:
        """The current std of the exploration noise."""
        return self.exploration(self.num_timesteps) if self.exploration else math.nan

    def _apply_exploration(self) -> None:
        if self.exploration is None or self.action_noise is None:
            return
        noises = (self.action_noise.noises if isinstance(self.action_noise, VectorizedActionNoise)
                  else [self.action_noise])
        sigma = self.exploration_sigma
        for noise in noises:
            noise.sigma = sigma

    def _on_step(self) -> None:
        super()._on_step()
        self._apply_exploration()
