"""The flat TD3 update (td3.flat_update, td3.precision = 'bf16'): SB3's update bit for bit in
float32, autograd's bit for bit with bfloat16 hidden layers; deterministic, resumable, and close
to float32 on the same batch."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn
from torch.nn import functional as F

from uav_marl.train.algorithms import build_model
from uav_marl.train.algorithms.td3_model import PaperTD3, denormals_flushed, flushes_denormals
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.flat_update import FlatTD3Update
from uav_marl.train.runner import load_run_model, train

pytestmark = pytest.mark.slow


def warmed_up_model(**overrides):
    """A smoke TD3 model (3 x 64 networks) with a buffer filled past its warm-up, not yet updated."""
    config = make_train_config("smoke", td3__hidden_layers=3, td3__hidden_units=64, **overrides)
    model = build_model(config, make_vec_env(config))
    model.learn(config.td3.warmup_steps, progress_bar=False)
    return model


def parameters(model):
    policy = model.policy
    return [p.detach().clone() for net in (policy.actor, policy.critic, policy.actor_target, policy.critic_target)
            for p in net.parameters()]


def train_from_same_state(model, steps, seed=7):
    np.random.seed(seed)
    torch.manual_seed(seed)
    model.train(gradient_steps=steps, batch_size=model.batch_size)
    return parameters(model)


def assert_same_training(reference, ours, steps=(5, 3)):
    for a, b in zip(parameters(reference), parameters(ours), strict=True):
        assert torch.equal(a, b)  # same seed, same warm-up: the two models start equal
    for n in steps:  # a second train() call goes on from the first one's views
        for a, b in zip(train_from_same_state(reference, n), train_from_same_state(ours, n), strict=True):
            assert torch.equal(a, b)
    assert reference._n_updates == ours._n_updates


@pytest.mark.parametrize(("n_step", "fused"), [(1, False), (3, False), (1, True)])
def test_flat_update_in_float32_is_sb3s_update(n_step, fused):
    # Same sampling, noise, losses (n-step discounts too), clipping, Adam (SB3's call or the fused
    # kernel called directly), delayed actor and Polyak averaging: the same parameters.
    settings = {"td3__n_step_returns": n_step, "td3__fused_optimizer": fused}
    assert_same_training(warmed_up_model(**settings), warmed_up_model(**settings, td3__flat_update=True))


def _autograd_mlp(x, net, hidden_dtype):
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(layers):
        if 0 < i < len(layers) - 1:
            x = F.linear(x.to(hidden_dtype), layer.weight.to(hidden_dtype), layer.bias.to(hidden_dtype))
        else:
            x = F.linear(x.float(), layer.weight, layer.bias)
        if i < len(layers) - 1:
            x = F.relu(x)
    return x


class AutogradBF16TD3(PaperTD3):
    """The reference: TD3's losses through autograd, hidden-to-hidden layers cast to bf16."""

    def train(self, gradient_steps, batch_size=100):
        policy, actor, critic = self.policy, self.actor, self.critic
        self._update_learning_rate([actor.optimizer, critic.optimizer])
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma
            noise = data.actions.clone().normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            with torch.no_grad():
                next_actions = (torch.tanh(_autograd_mlp(data.next_observations, policy.actor_target.mu,
                                                         torch.bfloat16)) + noise).clamp(-1, 1)
                inputs = torch.cat([data.next_observations, next_actions], 1)
                next_q = torch.cat([_autograd_mlp(inputs, q, torch.bfloat16)
                                    for q in policy.critic_target.q_networks], 1)
                target = data.rewards + (1 - data.dones) * discounts * next_q.min(1, keepdim=True).values
            inputs = torch.cat([data.observations, data.actions], 1)
            loss = sum(F.mse_loss(_autograd_mlp(inputs, q, torch.bfloat16), target) for q in critic.q_networks)
            critic.optimizer.zero_grad()
            loss.backward()
            critic.optimizer.step()
            if self._n_updates % self.policy_delay == 0:
                actions = torch.tanh(_autograd_mlp(data.observations, actor.mu, torch.bfloat16))
                q1 = _autograd_mlp(torch.cat([data.observations, actions], 1), critic.q_networks[0], torch.bfloat16)
                actor.optimizer.zero_grad()
                (-q1.mean()).backward()
                actor.optimizer.step()
                with torch.no_grad():
                    for net, target_net in ((critic, self.critic_target), (actor, self.actor_target)):
                        for p, t in zip(net.parameters(), target_net.parameters(), strict=True):
                            t.mul_(1 - self.tau).add_(p, alpha=self.tau)


@pytest.mark.parametrize(("n_step", "fused"), [(1, True), (3, False)])
def test_bf16_flat_update_is_autograd_through_bf16_hidden_layers(n_step, fused):
    settings = {"td3__n_step_returns": n_step, "td3__fused_optimizer": fused}
    reference = warmed_up_model(**settings)
    reference.__class__ = AutogradBF16TD3
    assert_same_training(reference, warmed_up_model(**settings, td3__precision="bf16"))


def test_bf16_losses_track_float32_on_the_same_batch():
    models = {dtype: warmed_up_model() for dtype in (torch.bfloat16, torch.float32)}
    data = models[torch.float32].replay_buffer.sample(64)
    losses = {}
    for dtype, model in models.items():
        update = FlatTD3Update(model.policy, dtype)
        args = (data.observations, data.actions, data.next_observations, data.rewards,
                (1 - data.dones) * model.gamma, torch.zeros_like(data.actions))
        losses[dtype] = (float(update.critic_step(*args)), float(update.actor_step(data.observations)))
    for bf16, fp32 in zip(losses[torch.bfloat16], losses[torch.float32], strict=True):
        assert bf16 == pytest.approx(fp32, rel=0.03, abs=1e-3)


def test_replaced_gradients_and_optimizer_state_are_noticed():
    # zero_grad(set_to_none=True) and an optimizer's load_state_dict replace the tensors the flat
    # update views; the next train() rebuilds its views and trains on as SB3 does.
    sb3, ours = warmed_up_model(td3__fused_optimizer=True), warmed_up_model(td3__fused_optimizer=True,
                                                                            td3__flat_update=True)
    assert_same_training(sb3, ours, steps=(4,))
    views = ours._flat_update
    for model in (sb3, ours):
        model.policy.zero_grad(set_to_none=True)
        model.critic.optimizer.load_state_dict(model.critic.optimizer.state_dict())
    assert not views.is_current()
    assert_same_training(sb3, ours, steps=(4,))
    assert ours._flat_update is not views


def test_weights_loaded_in_place_are_recast():
    # set_parameters() copies weights into the parameters in place (their views stay valid): the
    # bf16 copies must follow, or the next update would compute with the old weights.
    reference, ours = warmed_up_model(), warmed_up_model(td3__precision="bf16")
    reference.__class__ = AutogradBF16TD3
    assert_same_training(reference, ours, steps=(2,))
    other = warmed_up_model(run__seed=1).policy.state_dict()
    for model in (reference, ours):
        model.set_parameters({"policy": other}, exact_match=False)
    assert ours._flat_update.is_current()
    assert_same_training(reference, ours, steps=(3,))


def test_flushing_subnormals_is_scoped_to_its_block():
    def numpy_subnormal():  # numpy in the same thread sees the mode too
        return float(np.float32(1e-40) * np.float32(1.0))

    with denormals_flushed(True):
        assert flushes_denormals() and numpy_subnormal() == 0.0
    assert not flushes_denormals() and numpy_subnormal() > 0.0
    with denormals_flushed(False):
        assert not flushes_denormals()
    torch.set_flush_denormal(True)
    try:
        with denormals_flushed(True):
            pass
        assert flushes_denormals()  # a mode set outside the block is left as it was
    finally:
        torch.set_flush_denormal(False)


@pytest.mark.parametrize("settings", [{}, {"td3__precision": "bf16", "td3__fused_optimizer": True}])
def test_flushing_subnormals_in_the_update_keeps_the_parameters(settings):
    reference, ours = warmed_up_model(**settings), warmed_up_model(**settings, td3__flush_denormal=True)
    assert_same_training(reference, ours, steps=(2,))
    for model in (reference, ours):  # what long training leaves: subnormal first moments
        for state in model.critic.optimizer.state.values():
            state["exp_avg"][..., :8] = 1e-39
    flushing = []
    sample = ours.replay_buffer.sample
    ours.replay_buffer.sample = lambda *args, **kwargs: flushing.append(flushes_denormals()) or sample(*args, **kwargs)
    assert_same_training(reference, ours, steps=(4, 3))
    assert flushing == [True] * 7 and not flushes_denormals()  # on in the update, off after it
    moments = [[state["exp_avg"] for state in model.critic.optimizer.state.values()] for model in (reference, ours)]
    assert any(not torch.equal(a, b) for a, b in zip(*moments, strict=True))  # the flush did act


def test_policies_of_another_shape_are_refused():
    config = make_train_config("smoke", td3__precision="bf16")
    model = build_model(config, make_vec_env(config))
    model.policy.activation_fn = torch.nn.Tanh
    with pytest.raises(ValueError, match="ReLU"):
        FlatTD3Update(model.policy)
    model.policy.activation_fn = torch.nn.ReLU
    model.critic.optimizer.param_groups[0]["amsgrad"] = True
    with pytest.raises(ValueError, match="amsgrad"):
        FlatTD3Update(model.policy)
    with pytest.raises(ValueError, match="precision"):
        type(model)("MlpPolicy", make_vec_env(config), precision="fp16")


def test_bf16_training_is_deterministic_and_reloads_as_bf16(tmp_path):
    config = make_train_config("smoke", td3__precision="bf16", td3__fused_optimizer=True)
    first, second = train(config, tmp_path / "a"), train(config, tmp_path / "b")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(pd.read_csv(first / "metrics" / f"{kind}.csv").drop(columns="wall_seconds"),
                                      pd.read_csv(second / "metrics" / f"{kind}.csv").drop(columns="wall_seconds"))
    model, _ = load_run_model(first)
    assert model.precision == "bf16"
    assert all(group["fused"] for group in model.critic.optimizer.param_groups)
