"""TD3's gradient update with hand-written gradients over flat parameter buffers.

`FlatTD3Update` computes what SB3's ``TD3.train`` computes (the clipped double-Q target with
target-policy smoothing, the twin-critic MSE, the delayed actor loss through the first critic,
gradient clipping, Adam and Polyak averaging) without autograd: at the paper's network size
(3 x 256, batch 256) one update is a few dozen matmuls among about a thousand small ATen calls,
and on a CPU autograd's bookkeeping around them costs about as much as the matmuls themselves. Here
every forward keeps the activations its backward needs, every backward is the chain rule written
out with the same ATen ops autograd would call (``mm``, ``sum``, ``threshold_backward``,
``tanh_backward``), and the results are bit for bit those of autograd:

- ``hidden_dtype = float32``: SB3's update, parameter for parameter (tests/test_flat_update.py);
- ``hidden_dtype = bfloat16``: the hidden-to-hidden matmuls run in bf16 (on CPUs with AMX or
  AVX-512 BF16 about 4x faster than float32), the input and output layers in float32; weights,
  gradients, Adam's state, losses and targets stay float32.

Each network's parameters and gradients become views of one flat float32 buffer, so the bf16
weights are one cast per optimizer step rather than one per layer and forward, and with a fused
Adam the clip and the step are a handful of calls per network instead of the optimizer's Python.
The parameters stay the policy's own tensors (saving, loading, prediction and SB3's optimizers
see nothing new); anything that replaces them or the optimizer's state (``load_state_dict``,
``zero_grad(set_to_none=True)``) is noticed by `is_current`, and `PaperTD3` rebuilds the views.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn
from torch.nn import functional as F

threshold_backward = torch.ops.aten.threshold_backward  # ReLU's backward, as autograd calls it
tanh_backward = torch.ops.aten.tanh_backward

HIDDEN_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}
"""The hidden layers' dtype of the flat updates by ``td3.precision`` / ``ppo.precision``."""


def _views(tensors: Sequence[torch.Tensor], flat: torch.Tensor) -> list[torch.Tensor]:
    """Views of `flat` shaped and laid out like `tensors`, one after another."""
    views, offset = [], 0
    for tensor in tensors:
        views.append(flat[offset:offset + tensor.numel()].view(tensor.shape))
        offset += tensor.numel()
    return views


class _Layer:
    """One Linear layer: the weight and bias it computes with, and where its gradients go."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, weight_grad: torch.Tensor,
                 bias_grad: torch.Tensor) -> None:
        self.weight, self.bias, self.weight_grad, self.bias_grad = weight, bias, weight_grad, bias_grad


class FlatMLPs:
    """ReLU MLPs (no output activation) whose parameters and gradients are views of flat buffers.

    Args:
        nets: the MLPs (``nn.Sequential`` of Linear and ReLU layers).
        hidden_dtype: arithmetic of the hidden-to-hidden layers.
    """

    def __init__(self, nets: Sequence[nn.Module], hidden_dtype: torch.dtype) -> None:
        linears = [[m for m in net.modules() if isinstance(m, nn.Linear)] for net in nets]
        self.params = [t for layers in linears for m in layers for t in (m.weight, m.bias)]
        self.flat = torch.cat([p.detach().reshape(-1) for p in self.params])
        self.grad = torch.zeros_like(self.flat)
        self._values, self._grads = _views(self.params, self.flat), _views(self.params, self.grad)
        for param, value, grad in zip(self.params, self._values, self._grads, strict=True):
            param.data, param.grad = value, grad
        self.hidden_dtype = hidden_dtype
        # The hidden layers compute with a low-precision copy of the whole buffer: one cast per
        # refresh instead of one per layer and forward.
        self.low = self.flat.to(hidden_dtype) if hidden_dtype != torch.float32 else self.flat
        self._cast_versions = self._versions()
        low_values = _views(self.params, self.low)
        self.nets: list[list[_Layer]] = []
        index = 0
        for layers in linears:
            net = []
            for i in range(len(layers)):
                values = low_values if 0 < i < len(layers) - 1 else self._values
                net.append(_Layer(values[index], values[index + 1], self._grads[index], self._grads[index + 1]))
                index += 2
            self.nets.append(net)

    def is_current(self) -> bool:
        """Whether the parameters and their gradients are still this object's views."""
        return all(p.data_ptr() == v.data_ptr() and p.grad is not None and p.grad.data_ptr() == g.data_ptr()
                   for p, v, g in zip(self.params, self._values, self._grads, strict=True))

    def refresh(self) -> None:
        """Recast the hidden layers' low-precision weights after the parameters changed."""
        if self.low is not self.flat:
            self.low.copy_(self.flat)
        self._cast_versions = self._versions()

    def _versions(self) -> list[int]:
        return [p._version for p in self.params]  # bumped by every in-place write to a parameter

    def refresh_if_changed(self) -> None:
        """`refresh` when the parameters were written since (e.g. ``load_state_dict`` in place)."""
        if self._versions() != self._cast_versions:
            self.refresh()

    def forward(self, net: int, x: torch.Tensor, keep: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output of MLP `net` and, with `keep`, every layer's input (what its backward needs)."""
        layers = self.nets[net]
        last, inputs = len(layers) - 1, []
        for i, layer in enumerate(layers):
            x = x.to(self.hidden_dtype) if 0 < i < last else x.float()
            if keep:
                inputs.append(x)
            x = F.linear(x, layer.weight, layer.bias)
            if i < last:
                x = x.relu_()
        return x, inputs

    def backward(self, net: int, grad: torch.Tensor, inputs: list[torch.Tensor], weights: bool = True,
                 input_grad: bool = False) -> torch.Tensor | None:
        """Backpropagate `grad` (d loss / d output) through MLP `net` from its `forward` inputs.

        Writes the parameter gradients with `weights`; returns d loss / d input with `input_grad`.
        """
        layers = self.nets[net]
        for i in reversed(range(len(layers))):
            layer, x = layers[i], inputs[i]
            grad = grad.to(x.dtype)  # the backward of the cast in front of this layer
            if weights:  # (copied, cast to float32: mm with out= can round differently from autograd's)
                layer.weight_grad.copy_(torch.mm(grad.t(), x))
                layer.bias_grad.copy_(torch.sum(grad, 0))
            if i > 0:  # x is the ReLU output of layer i - 1 (cast alike, so the same zeros)
                grad = threshold_backward(grad.mm(layer.weight), x, 0)
            elif input_grad:
                grad = grad.mm(layer.weight)
        return grad if input_grad else None


class FlatTD3Update:
    """SB3's TD3 gradient step over a TD3 MlpPolicy, through `FlatMLPs`.

    Args:
        policy: the SB3 ``TD3Policy`` of an MlpPolicy: ReLU MLPs, a tanh actor output, flat
            observations through a FlattenExtractor, critics with their own extractor, and Adam
            optimizers (SB3's or `ClippedAdam`) without amsgrad, maximize or decoupled weight decay.
        hidden_dtype: arithmetic of the hidden-to-hidden layers (float32 gives SB3's update).

    Raises:
        ValueError: for a policy of another shape, whose update this class would get wrong.
    """

    def __init__(self, policy: TD3Policy, hidden_dtype: torch.dtype = torch.bfloat16) -> None:
        optimizers = (policy.actor.optimizer, policy.critic.optimizer)
        shape_ok = (policy.activation_fn is nn.ReLU and not policy.share_features_extractor
                    and isinstance(policy.actor.features_extractor, FlattenExtractor)
                    and isinstance(policy.critic.features_extractor, FlattenExtractor)
                    and isinstance(policy.actor.mu[-1], nn.Tanh)
                    and all(isinstance(o, torch.optim.Adam) and len(o.param_groups) == 1
                            and not any(o.param_groups[0].get(flag) for flag in
                                        ("amsgrad", "maximize", "decoupled_weight_decay"))
                            for o in optimizers))
        if not shape_ok:
            raise ValueError("the flat TD3 update needs an MlpPolicy with ReLU layers, a tanh actor, flat "
                             "observations (critic features not shared) and Adam without amsgrad, maximize or "
                             "decoupled weight decay; train this "
                             "policy with td3.precision = 'fp32' and td3.flat_update = false")
        self.policy = policy
        self.actor = FlatMLPs([policy.actor.mu], hidden_dtype)
        self.actor_target = FlatMLPs([policy.actor_target.mu], hidden_dtype)
        self.critic = FlatMLPs(policy.critic.q_networks, hidden_dtype)
        self.critic_target = FlatMLPs(policy.critic_target.q_networks, hidden_dtype)
        self.obs_dim = policy.actor.mu[0].in_features
        self.actor_adam = _AdamStep(policy.actor.optimizer, self.actor)
        self.critic_adam = _AdamStep(policy.critic.optimizer, self.critic)

    @property
    def nets(self) -> tuple[FlatMLPs, ...]:
        return self.actor, self.actor_target, self.critic, self.critic_target

    def is_current(self) -> bool:
        """Whether the policy's parameters, gradients and Adam state are still the ones viewed here."""
        return (all(net.is_current() for net in self.nets)
                and self.actor_adam.is_current() and self.critic_adam.is_current())

    def refresh_if_changed(self) -> None:
        """Recast the low-precision weights of every network whose parameters were written outside
        this update (call before a run of steps)."""
        for net in self.nets:
            net.refresh_if_changed()

    def critic_step(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor, rewards: torch.Tensor,
                    not_done_discounts: torch.Tensor, smoothing: torch.Tensor) -> torch.Tensor:
        """One critic update; returns its loss (the sum of the twin critics' MSEs)."""
        with torch.no_grad():
            next_actions, _ = self.actor_target.forward(0, next_obs, keep=False)
            next_actions = (torch.tanh(next_actions) + smoothing).clamp(-1, 1)
            next_inputs = torch.cat([next_obs, next_actions], 1)
            next_q = torch.cat([self.critic_target.forward(i, next_inputs, keep=False)[0]
                                for i in range(len(self.critic.nets))], 1)
            target_q = rewards + not_done_discounts * next_q.min(1, keepdim=True).values
            inputs, loss = torch.cat([obs, actions], 1), 0
            for i in range(len(self.critic.nets)):
                q, kept = self.critic.forward(i, inputs, keep=True)
                error = q - target_q
                loss = loss + error.square().mean()
                self.critic.backward(i, error * (2.0 / error.numel()), kept)  # F.mse_loss's backward
            self.critic_adam.step()
        return loss

    def actor_step(self, obs: torch.Tensor) -> torch.Tensor:
        """One actor update (minus the first critic's mean Q of the actor's actions); returns its loss."""
        with torch.no_grad():
            pre_tanh, kept_actor = self.actor.forward(0, obs, keep=True)
            actions = torch.tanh(pre_tanh)
            q, kept_critic = self.critic.forward(0, torch.cat([obs, actions], 1), keep=True)
            input_grad = self.critic.backward(0, torch.full_like(q, -1.0 / q.numel()), kept_critic, weights=False,
                                              input_grad=True)
            self.actor.backward(0, tanh_backward(input_grad[:, self.obs_dim:], actions), kept_actor)
            self.actor_adam.step()
        return -q.mean()

    def polyak(self, tau: float) -> None:
        """SB3's polyak_update of both target networks, as two foreach ops each."""
        with torch.no_grad():
            for net, target in ((self.critic, self.critic_target), (self.actor, self.actor_target)):
                torch._foreach_mul_(target.params, 1 - tau)
                torch._foreach_add_(target.params, net.params, alpha=tau)
                target.refresh()


class _AdamStep:
    """The clip and Adam step of one network's optimizer.

    A fused Adam is stepped directly: the global-norm clip as `ClippedAdam` (and
    ``clip_grad_norm_``) computes it, then torch's fused kernel on the optimizer's own state, which
    is what ``optimizer.step()`` does without its per-call Python work. Any other Adam is stepped
    through ``optimizer.step()``.
    """

    def __init__(self, optimizer: torch.optim.Adam, net: FlatMLPs) -> None:
        self.optimizer, self.net = optimizer, net
        group = optimizer.param_groups[0]
        self.params = list(group["params"])  # the optimizer's order, which the clip's sum follows
        if {id(p) for p in self.params} != {id(p) for p in net.params}:
            raise ValueError("the optimizer's parameters are not the network's")
        self.direct = bool(group.get("fused"))
        if not self.direct:
            return
        for param in self.params:
            state = optimizer.state[param]
            if not state:  # as Adam's first step creates it
                state["step"] = torch.tensor(0.0, dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(param, memory_format=torch.preserve_format)
        self.states = [optimizer.state[p] for p in self.params]
        self.tensors = {key: [state[key] for state in self.states] for key in ("step", "exp_avg", "exp_avg_sq")}

    def is_current(self) -> bool:
        if not self.direct:
            return True
        return all(self.optimizer.state.get(p) is state and all(state[k] is t[i] for k, t in self.tensors.items())
                   for i, (p, state) in enumerate(zip(self.params, self.states, strict=True)))

    def step(self) -> None:
        if self.direct:
            self._fused_step()
        else:
            self.optimizer.step()
        self.net.refresh()

    def _fused_step(self) -> None:
        grads = [p.grad for p in self.params]
        max_norm = getattr(self.optimizer, "max_grad_norm", None)
        if max_norm is not None:
            norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2)), 2)
            self.net.grad.mul_(torch.clamp(max_norm / (norm + 1e-6), max=1.0))
            self.optimizer.last_grad_norm = float(norm)
        group = self.optimizer.param_groups[0]
        torch._foreach_add_(self.tensors["step"], 1)
        torch._fused_adam_(self.params, grads, self.tensors["exp_avg"], self.tensors["exp_avg_sq"], [],
                           self.tensors["step"], lr=group["lr"], beta1=group["betas"][0], beta2=group["betas"][1],
                           weight_decay=group["weight_decay"], eps=group["eps"], amsgrad=False, maximize=False)
