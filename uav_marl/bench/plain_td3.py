"""The plain-torch TD3 update loop: the baseline our SB3-based TD3 is timed against.

`PlainTD3` is TD3's gradient update (Fujimoto et al. 2018) written directly in torch, with the
settings our `PaperTD3` uses: an actor and two critics of the same MLP shape, Adam at 3e-4,
global gradient-norm clipping of actor and critics, target-policy smoothing noise, a delayed
actor and Polyak-averaged targets. It samples uniform minibatches from a fixed buffer of
transitions and has nothing else (no environment loop, no logging), so its update rate is what
the networks and the batch cost on this machine; the benchmark reports our rate against it.
It is a timing reference, not a training algorithm of the project.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn


def mlp(inputs: int, outputs: int, hidden: Sequence[int], squash: bool) -> nn.Sequential:
    """ReLU MLP with `hidden` layer widths; a final tanh when `squash` (the actor)."""
    layers: list[nn.Module] = []
    width = inputs
    for units in hidden:
        layers += [nn.Linear(width, units), nn.ReLU()]
        width = units
    layers.append(nn.Linear(width, outputs))
    if squash:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class PlainTD3:
    """TD3's networks, optimizers and update step in plain torch.

    Args:
        obs_dim, act_dim: observation and action sizes (actions in [-1, 1]).
        hidden: hidden layer widths of actor and critics.
        learning_rate, max_grad_norm, gamma, tau, policy_delay, noise, noise_clip: TD3's settings.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], learning_rate: float = 3e-4,
                 max_grad_norm: float = 1.0, gamma: float = 0.99, tau: float = 0.005, policy_delay: int = 2,
                 noise: float = 0.2, noise_clip: float = 0.5) -> None:
        self.max_grad_norm, self.gamma, self.tau = max_grad_norm, gamma, tau
        self.policy_delay, self.noise, self.noise_clip = policy_delay, noise, noise_clip
        self.actor = mlp(obs_dim, act_dim, hidden, True)
        self.critics = [mlp(obs_dim + act_dim, 1, hidden, False) for _ in range(2)]
        self.actor_target = mlp(obs_dim, act_dim, hidden, True)
        self.critic_targets = [mlp(obs_dim + act_dim, 1, hidden, False) for _ in range(2)]
        self.actor_target.load_state_dict(self.actor.state_dict())
        for target, critic in zip(self.critic_targets, self.critics, strict=True):
            target.load_state_dict(critic.state_dict())
        self.critic_params = [p for c in self.critics for p in c.parameters()]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), learning_rate)
        self.critic_opt = torch.optim.Adam(self.critic_params, learning_rate)
        self.updates = 0

    def update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, nxt: torch.Tensor,
               done: torch.Tensor) -> None:
        """One TD3 update on a minibatch: both critics, and every `policy_delay` updates the actor
        and the targets."""
        with torch.no_grad():
            smoothing = (torch.randn_like(act) * self.noise).clamp(-self.noise_clip, self.noise_clip)
            next_act = (self.actor_target(nxt) + smoothing).clamp(-1, 1)
            next_in = torch.cat([nxt, next_act], 1)
            target_q = rew + self.gamma * (1 - done) * torch.min(*(t(next_in) for t in self.critic_targets))
        current = torch.cat([obs, act], 1)
        critic_loss = sum(nn.functional.mse_loss(c(current), target_q) for c in self.critics)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critic_params, self.max_grad_norm)
        self.critic_opt.step()
        if self.updates % self.policy_delay == 0:
            actor_loss = -self.critics[0](torch.cat([obs, self.actor(obs)], 1)).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            self.actor_opt.step()
            with torch.no_grad():
                pairs = ((self.actor, self.actor_target), *zip(self.critics, self.critic_targets, strict=True))
                for net, target in pairs:
                    params, targets = list(net.parameters()), list(target.parameters())
                    torch._foreach_mul_(targets, 1 - self.tau)
                    torch._foreach_add_(targets, params, alpha=self.tau)
        self.updates += 1


def plain_td3_seconds(buffer: Mapping[str, np.ndarray], hidden: Sequence[int], batch: int, updates: int,
                      max_grad_norm: float = 1.0, **settings: Any) -> float:
    """Seconds for `updates` `PlainTD3` updates on uniform minibatches of `buffer` (arrays 'obs',
    'act', 'rew', 'next', 'done' with one row per transition)."""
    data = {k: torch.as_tensor(v) for k, v in buffer.items()}
    td3 = PlainTD3(data["obs"].shape[1], data["act"].shape[1], hidden, max_grad_norm=max_grad_norm, **settings)
    size = len(data["obs"])
    start = time.perf_counter()
    for _ in range(updates):
        idx = torch.randint(0, size, (batch,))
        td3.update(*(data[k][idx] for k in ("obs", "act", "rew", "next", "done")))
    return time.perf_counter() - start
