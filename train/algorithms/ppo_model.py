"""The SB3 side of the paper's PPO: `PaperPPO`, SB3's PPO whose update can run on `FlatPPOUpdate`
(``ppo.flat_update``, ``ppo.precision``). `uav_marl.train.algorithms.ppo` is the rest of what
uav-marl knows about PPO."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv

from uav_marl.train.algorithms.base import PRECISIONS
from uav_marl.train.config import TrainConfig
from uav_marl.train.flat_ppo_update import FlatPPOUpdate
from uav_marl.train.flat_update import HIDDEN_DTYPES


class PaperPPO(PPO):
    """SB3's PPO, whose minibatch updates can run on `FlatPPOUpdate` (hand-written gradients through the
    MLPs over flat parameter buffers); with 'fp32' and no flat update it is SB3's PPO as it is.

    Args:
        precision: the hidden layers' arithmetic, 'fp32' or 'bf16' (which runs on `FlatPPOUpdate`).
        flat_update: train 'fp32' with `FlatPPOUpdate` instead of SB3's ``train``.
    """

    def __init__(self, *args: Any, precision: str = "fp32", flat_update: bool = False, **kwargs: Any) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision: got {precision!r}; allowed: {', '.join(PRECISIONS)}")
        self.precision = precision
        self.flat_update = flat_update
        self._flat_update: FlatPPOUpdate | None = None
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_flat_update"]

    @classmethod
    def from_config(cls, config: TrainConfig, venv: VecEnv) -> PaperPPO:
        """SB3's PPO with the paper's settings of `config` on `venv`, seeded with ``run.seed`` (SB3's
        update unless ``ppo.precision`` or ``ppo.flat_update`` picks the flat one)."""
        ppo = config.ppo
        layers = [ppo.hidden_units] * ppo.hidden_layers
        return cls(
            "MlpPolicy", venv, learning_rate=ppo.learning_rate, n_steps=ppo.n_steps, batch_size=ppo.batch_size,
            n_epochs=ppo.n_epochs, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda, clip_range=ppo.clip_range,
            ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef, max_grad_norm=ppo.max_grad_norm,
            policy_kwargs={"net_arch": {"pi": layers, "vf": layers},
                           **({"optimizer_kwargs": {"fused": True}} if ppo.fused_optimizer else {})},
            precision=ppo.precision, flat_update=ppo.flat_update, seed=config.run.seed, device="cpu", verbose=0,
        )

    def train(self) -> None:
        """SB3's PPO update, or the same update through `FlatPPOUpdate` (the same minibatches, drawn
        as SB3 draws them, and the same logged values)."""
        if self.precision == "fp32" and not self.flat_update:
            super().train()
            return
        if self.clip_range_vf is not None or self.target_kl is not None or not self.normalize_advantage or self.use_sde:
            raise ValueError("the flat PPO update supports normalised advantages without value clipping, KL "
                             "early stop or gSDE (what uav-marl's PPO uses)")
        update = self._flat_update
        if update is None or update.policy is not self.policy or not update.is_current():
            update = self._flat_update = FlatPPOUpdate(self.policy, HIDDEN_DTYPES[self.precision])
        update.refresh_if_changed()  # e.g. set_parameters() loaded weights in place
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        stats = []
        for _ in range(self.n_epochs):
            epoch = [update.step(data, clip_range, self.ent_coef, self.vf_coef, self.max_grad_norm)
                     for data in self.rollout_buffer.get(self.batch_size)]
            stats += epoch
            self._n_updates += 1
        buffer = self.rollout_buffer
        for key, name in (("entropy_loss", "entropy_loss"), ("policy_gradient_loss", "policy_loss"),
                          ("value_loss", "value_loss"), ("clip_fraction", "clip_fraction")):
            self.logger.record(f"train/{key}", np.mean([getattr(s, name).item() for s in stats]))
        self.logger.record("train/approx_kl", np.mean([s.approx_kl.numpy() for s in epoch]))  # SB3: the last epoch's
        self.logger.record("train/loss", stats[-1].loss.item())
        self.logger.record("train/explained_variance",
                           explained_variance(buffer.values.flatten(), buffer.returns.flatten()))
        self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
