"""PPO's minibatch update with hand-written gradients through the policy's MLPs, over flat buffers.

`FlatPPOUpdate` computes what SB3's ``PPO.train`` computes for one minibatch (the clipped surrogate,
the value MSE and the entropy bonus of the diagonal Gaussian policy, SB3's advantage normalisation,
the global-norm gradient clip and Adam) with the policy's two MLPs (actor and value network: tanh
hidden layers and a linear output layer each) evaluated and differentiated by hand:

- the MLPs' forward keeps what their backward needs, and the backward is the chain rule written
  out with the ATen ops autograd calls (``mm``, ``sum``, ``tanh_backward``), so that no autograd
  graph is built around the dozen large matmuls that make up most of the work;
- the loss on the networks' outputs (a few ops on batch x action-sized tensors) goes through
  autograd, with SB3's own distribution code, which yields the gradients of the action means, the
  values and ``log_std`` that the hand-written backward starts from.

``hidden_dtype = float32`` gives SB3's update; ``bfloat16`` runs the hidden-to-hidden matmuls (and
their tanh) in bf16, the input and output layers in float32; weights, gradients, Adam's state and
the loss stay float32. bf16 pays only on CPUs with bf16 matmul units (AMX, AVX-512 BF16): on one
without them oneDNN emulates it at several times the cost of float32 (BENCHMARKS.md).

The policy's parameters and gradients become views of one flat float32 buffer (hidden-to-hidden
layers first, so their bf16 copy is one cast per optimizer step); they stay the policy's own
tensors, so rollouts, saving and loading see nothing new. Anything that replaces them or Adam's
state is noticed by `FlatPPOUpdate.is_current`, and `PaperPPO` rebuilds the views.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from stable_baselines3.common.buffers import RolloutBufferSamples
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn
from torch.nn import functional as F

from uav_marl.train.flat_update import _AdamStep, _views

tanh_backward = torch.ops.aten.tanh_backward


@dataclass(frozen=True)
class _Layer:
    """One Linear layer: the weight and bias it computes with (in its dtype), and its gradients."""

    weight: torch.Tensor
    bias: torch.Tensor
    weight_grad: torch.Tensor
    bias_grad: torch.Tensor


@dataclass(frozen=True)
class MinibatchStats:
    """What SB3's ``PPO.train`` logs about one minibatch (0-d tensors)."""

    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    entropy_loss: torch.Tensor
    loss: torch.Tensor
    clip_fraction: torch.Tensor
    approx_kl: torch.Tensor


def _linears(net: nn.Module) -> list[nn.Linear]:
    return [m for m in net.modules() if isinstance(m, nn.Linear)]


class FlatActorCritic:
    """The policy's actor and value MLPs with all the policy's parameters and gradients as views of
    one flat float32 buffer.

    Net 0 is the actor (``mlp_extractor.policy_net`` then ``action_net``: the action means), net 1
    the value network (``mlp_extractor.value_net`` then ``value_net``).

    Args:
        policy: an SB3 ``ActorCriticPolicy`` with tanh MLPs and a state-independent ``log_std``.
        hidden_dtype: arithmetic of the hidden-to-hidden layers.
    """

    def __init__(self, policy: ActorCriticPolicy, hidden_dtype: torch.dtype) -> None:
        extractor = policy.mlp_extractor
        linears = [[*_linears(extractor.policy_net), policy.action_net],
                   [*_linears(extractor.value_net), policy.value_net]]
        hidden = [t for layers in linears for m in layers[1:-1] for t in (m.weight, m.bias)]
        outer = [t for layers in linears for m in (layers[0], layers[-1]) for t in (m.weight, m.bias)]
        self.params = [*hidden, policy.log_std, *outer]
        if {id(p) for p in self.params} != {id(p) for p in policy.parameters()}:
            raise ValueError("the policy has parameters outside its two MLPs and log_std")
        self.flat = torch.cat([p.detach().reshape(-1) for p in self.params])
        self.grad = torch.zeros_like(self.flat)
        self._values, self._grads = _views(self.params, self.flat), _views(self.params, self.grad)
        for param, value, grad in zip(self.params, self._values, self._grads, strict=True):
            param.data, param.grad = value, grad
        self.log_std_grad = self._grads[len(hidden)]
        # The hidden layers compute with a low-precision copy of their part of the buffer: one cast
        # per optimizer step instead of one per layer and forward.
        hidden_size = sum(t.numel() for t in hidden)
        self.hidden_dtype = hidden_dtype
        self.low = self.flat[:hidden_size]
        if hidden_dtype != torch.float32:
            self.low = self.low.to(hidden_dtype)
        low_values = _views(hidden, self.low)
        grads = dict(zip(map(id, self.params), self._grads, strict=True))
        lows = dict(zip(map(id, hidden), low_values, strict=True))
        self.nets = [[_Layer(lows.get(id(m.weight), m.weight), lows.get(id(m.bias), m.bias), grads[id(m.weight)],
                             grads[id(m.bias)]) for m in layers] for layers in linears]
        self._cast_versions = self._versions()

    def is_current(self) -> bool:
        """Whether the parameters and their gradients are still this object's views."""
        return all(p.data_ptr() == v.data_ptr() and p.grad is not None and p.grad.data_ptr() == g.data_ptr()
                   for p, v, g in zip(self.params, self._values, self._grads, strict=True))

    def refresh(self) -> None:
        """Recast the hidden layers' low-precision weights after the parameters changed."""
        if self.hidden_dtype != torch.float32:
            self.low.copy_(self.flat[:self.low.numel()])
        self._cast_versions = self._versions()

    def _versions(self) -> list[int]:
        return [p._version for p in self.params]  # bumped by every in-place write to a parameter

    def refresh_if_changed(self) -> None:
        """`refresh` when the parameters were written since (e.g. ``load_state_dict`` in place)."""
        if self._versions() != self._cast_versions:
            self.refresh()

    def forward(self, net: int, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor], list[torch.Tensor]]:
        """Output of MLP `net` (float32), every layer's input and every hidden layer's tanh output."""
        layers = self.nets[net]
        last, inputs, outputs = len(layers) - 1, [], []
        for i, layer in enumerate(layers):
            x = x.to(self.hidden_dtype) if 0 < i < last else x.float()
            inputs.append(x)
            x = F.linear(x, layer.weight, layer.bias)
            if i < last:
                x = x.tanh_()
                outputs.append(x)
        return x, inputs, outputs

    def backward(self, net: int, grad: torch.Tensor, inputs: list[torch.Tensor], outputs: list[torch.Tensor]) -> None:
        """Write the gradients of MLP `net`'s parameters for `grad` (d loss / d output, float32)
        from its `forward`'s inputs and tanh outputs."""
        layers = self.nets[net]
        for i in reversed(range(len(layers))):
            layer, x = layers[i], inputs[i]
            # (copied, cast to float32: the backward of the cast of the weights to the layer's dtype)
            layer.weight_grad.copy_(torch.mm(grad.t(), x))
            layer.bias_grad.copy_(torch.sum(grad, 0))
            if i > 0:  # through the cast in front of this layer, then the previous layer's tanh
                grad = tanh_backward(grad.mm(layer.weight).to(outputs[i - 1].dtype), outputs[i - 1])


class FlatPPOUpdate:
    """SB3's PPO minibatch step over an ActorCriticPolicy, through `FlatActorCritic`.

    Args:
        policy: the SB3 ``ActorCriticPolicy`` of an MlpPolicy with a Box action space: separate tanh
            MLPs for actor and value (``net_arch`` with ``pi`` and ``vf``), flat observations through
            a FlattenExtractor, a diagonal Gaussian without gSDE, and an Adam optimizer without amsgrad,
            maximize or decoupled weight decay.
        hidden_dtype: arithmetic of the hidden-to-hidden layers (float32 gives SB3's update).

    Raises:
        ValueError: for a policy of another shape, whose update this class would get wrong.
    """

    def __init__(self, policy: ActorCriticPolicy, hidden_dtype: torch.dtype = torch.bfloat16) -> None:
        optimizer = policy.optimizer
        extractors = (policy.features_extractor, policy.pi_features_extractor, policy.vf_features_extractor)
        shape_ok = (policy.activation_fn is nn.Tanh and isinstance(policy.action_dist, DiagGaussianDistribution)
                    and not policy.squash_output and all(isinstance(e, FlattenExtractor) for e in extractors)
                    and isinstance(optimizer, torch.optim.Adam) and len(optimizer.param_groups) == 1
                    and not any(optimizer.param_groups[0].get(flag)
                                for flag in ("amsgrad", "maximize", "decoupled_weight_decay")))
        if not shape_ok:
            raise ValueError("the flat PPO update needs an MlpPolicy with tanh layers, flat observations, a "
                             "diagonal Gaussian without gSDE and Adam without amsgrad, maximize or decoupled weight "
                             "decay; train this policy with ppo.precision = 'fp32' and ppo.flat_update = false")
        self.policy = policy
        self.nets = FlatActorCritic(policy, hidden_dtype)
        self.adam = _AdamStep(optimizer, self.nets)
        self.clipped = list(optimizer.param_groups[0]["params"])  # the order clip_grad_norm_'s sum follows

    def is_current(self) -> bool:
        """Whether the policy's parameters, gradients and Adam state are still the ones viewed here."""
        return self.nets.is_current() and self.adam.is_current()

    def refresh_if_changed(self) -> None:
        """Recast the low-precision weights if the parameters were written outside this update
        (call before a run of steps)."""
        self.nets.refresh_if_changed()

    def step(self, data: RolloutBufferSamples, clip_range: float, ent_coef: float, vf_coef: float,
             max_grad_norm: float) -> MinibatchStats:
        """One minibatch update, as SB3's ``PPO.train`` makes it with advantage normalisation, no
        value clipping and no KL early stop; returns what it logs."""
        policy, nets = self.policy, self.nets
        with torch.no_grad():
            means, actor_inputs, actor_outputs = nets.forward(0, data.observations)
            values, value_inputs, value_outputs = nets.forward(1, data.observations)
        means.requires_grad_()
        values.requires_grad_()
        distribution = policy.action_dist.proba_distribution(means, policy.log_std)
        log_prob = distribution.log_prob(data.actions)
        advantages = data.advantages
        if len(advantages) > 1:  # as SB3 (normalising one advantage makes no sense)
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        ratio = torch.exp(log_prob - data.old_log_prob)
        policy_loss = -torch.min(advantages * ratio, advantages * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)
                                 ).mean()
        value_loss = F.mse_loss(data.returns, values.flatten())
        entropy_loss = -torch.mean(distribution.entropy())
        loss = policy_loss + ent_coef * entropy_loss + vf_coef * value_loss
        means_grad, values_grad, log_std_grad = torch.autograd.grad(loss, (means, values, policy.log_std))
        with torch.no_grad():
            nets.log_std_grad.copy_(log_std_grad)
            nets.backward(0, means_grad, actor_inputs, actor_outputs)
            nets.backward(1, values_grad, value_inputs, value_outputs)
            torch.nn.utils.clip_grad_norm_(self.clipped, max_grad_norm)
            self.adam.step()
            log_ratio = log_prob.detach() - data.old_log_prob
            return MinibatchStats(
                policy_loss.detach(), value_loss.detach(), entropy_loss.detach(), loss.detach(),
                torch.mean((torch.abs(ratio.detach() - 1) > clip_range).float()),
                torch.mean((torch.exp(log_ratio) - 1) - log_ratio))

