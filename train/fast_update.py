"""A faster TD3 gradient update over the networks of an SB3 `TD3Policy`.

`BF16Update` computes the losses of SB3's ``TD3.train`` (the same targets, target-policy
smoothing, twin-critic minimum and delayed actor) on the same parameters, with the
hidden-to-hidden layers of every network in bfloat16: on CPUs with AMX or AVX-512 BF16 units a
256 x 256 matmul is about 4x faster than in float32, where the input layer (36 to 43 inputs)
and the single-output layer gain nothing and stay float32. Weights, stored gradients, Adam's
state, losses and targets stay float32 (those matmuls and their backward are computed in bf16),
and the optimizers are those SB3 built, so clipping, saving, loading, prediction and resuming
are untouched. The actor loss differentiates through detached critic weights: SB3 computes critic
gradients there and then discards them (the critic's next ``zero_grad``), so this only skips
work. `PaperTD3` uses it when ``td3.precision = "bf16"``; ``"fp32"`` is SB3's own update.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn
from torch.nn import functional as F

Layers = list[tuple[torch.Tensor, torch.Tensor]]


def linear_layers(net: nn.Module) -> Layers:
    """(weight, bias) of every Linear layer of an MLP, in order."""
    return [(m.weight, m.bias) for m in net.modules() if isinstance(m, nn.Linear)]


def mlp_forward(x: torch.Tensor, layers: Layers, hidden_dtype: torch.dtype) -> torch.Tensor:
    """A ReLU MLP without output activation, its hidden-to-hidden layers in `hidden_dtype`."""
    last = len(layers) - 1
    for i, (weight, bias) in enumerate(layers):
        if 0 < i < last:
            x = F.linear(x.to(hidden_dtype), weight.to(hidden_dtype), bias.to(hidden_dtype))
        else:
            x = F.linear(x.float(), weight, bias)
        if i < last:
            x = F.relu(x)
    return x


class BF16Update:
    """TD3's critic and actor losses over an SB3 TD3 MlpPolicy, hidden layers in `hidden_dtype`.

    Args:
        policy: the SB3 ``TD3Policy`` of an MlpPolicy: ReLU MLPs, a tanh actor output, flat
            observations through a FlattenExtractor, critics with their own extractor.
        hidden_dtype: arithmetic of the hidden-to-hidden layers (float32 gives SB3's update).

    Raises:
        ValueError: for a policy of another shape, whose update this class would get wrong.
    """

    def __init__(self, policy: TD3Policy, hidden_dtype: torch.dtype = torch.bfloat16) -> None:
        shape_ok = (policy.activation_fn is nn.ReLU and not policy.share_features_extractor
                    and isinstance(policy.actor.features_extractor, FlattenExtractor)
                    and isinstance(policy.critic.features_extractor, FlattenExtractor)
                    and isinstance(policy.actor.mu[-1], nn.Tanh))
        if not shape_ok:
            raise ValueError("BF16Update needs an MlpPolicy with ReLU layers, a tanh actor and flat observations "
                             "(critic features not shared); train this policy with td3.precision = 'fp32'")
        self.hidden_dtype = hidden_dtype
        # The parameters are updated in place (optimizer steps, Polyak, load_state_dict), so the
        # layer lists stay valid for the policy's life.
        self.policy = policy
        self.actor, self.actor_target = linear_layers(policy.actor.mu), linear_layers(policy.actor_target.mu)
        self.critics = [linear_layers(q) for q in policy.critic.q_networks]
        self.critic_targets = [linear_layers(q) for q in policy.critic_target.q_networks]

    def _q_values(self, nets: list[Layers], obs: torch.Tensor, actions: torch.Tensor) -> list[torch.Tensor]:
        inputs = torch.cat([obs, actions], 1)
        return [mlp_forward(inputs, layers, self.hidden_dtype) for layers in nets]

    def _action(self, layers: Layers, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(mlp_forward(obs, layers, self.hidden_dtype))

    def critic_loss(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor, rewards: torch.Tensor,
                    not_done_discounts: torch.Tensor, smoothing: torch.Tensor) -> torch.Tensor:
        """Sum over the twin critics of the MSE to the clipped double-Q target (as SB3's TD3)."""
        with torch.no_grad():
            next_actions = (self._action(self.actor_target, next_obs) + smoothing).clamp(-1, 1)
            next_q = torch.cat(self._q_values(self.critic_targets, next_obs, next_actions), 1)
            target_q = rewards + not_done_discounts * next_q.min(1, keepdim=True).values
        return sum(F.mse_loss(q, target_q) for q in self._q_values(self.critics, obs, actions))

    def actor_loss(self, obs: torch.Tensor) -> torch.Tensor:
        """Minus the first critic's mean Q of the actor's actions (gradients reach the actor only)."""
        first_critic = [(w.detach(), b.detach()) for w, b in self.critics[0]]
        (q1,) = self._q_values([first_critic], obs, self._action(self.actor, obs))
        return -q1.mean()
