"""The bf16 TD3 update (td3.precision = 'bf16'): the same algorithm as SB3's, deterministic,
resumable, and close to float32 on the same batch."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from uav_marl.train.algorithms import build_model
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.fast_update import BF16Update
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


@pytest.mark.parametrize("n_step", [1, 3])
def test_bf16_update_in_float32_is_sb3s_update(n_step):
    # With its hidden layers in float32, BF16Update must be SB3's TD3 update: same sampling, noise,
    # losses (n-step discounts too), clipping, delayed actor and Polyak averaging, so the same
    # parameters after 5 updates.
    sb3 = warmed_up_model(td3__n_step_returns=n_step)
    ours = warmed_up_model(td3__n_step_returns=n_step, td3__precision="bf16")
    for a, b in zip(parameters(sb3), parameters(ours), strict=True):
        assert torch.equal(a, b)  # same seed, same warm-up: the two models start equal
    ours._bf16_update = BF16Update(ours.policy, hidden_dtype=torch.float32)
    after_sb3, after_ours = train_from_same_state(sb3, 5), train_from_same_state(ours, 5)
    assert sb3._n_updates == ours._n_updates
    for a, b in zip(after_sb3, after_ours, strict=True):
        assert torch.equal(a, b)


def test_bf16_losses_track_float32_on_the_same_batch():
    model = warmed_up_model(td3__precision="bf16")
    data = model.replay_buffer.sample(model.batch_size)
    smoothing = torch.zeros_like(data.actions)
    not_done = (1 - data.dones) * model.gamma
    args = (data.observations, data.actions, data.next_observations, data.rewards, not_done, smoothing)
    bf16, fp32 = BF16Update(model.policy), BF16Update(model.policy, hidden_dtype=torch.float32)
    with torch.no_grad():
        assert float(bf16.critic_loss(*args)) == pytest.approx(float(fp32.critic_loss(*args)), rel=0.03)
        assert float(bf16.actor_loss(data.observations)) == pytest.approx(
            float(fp32.actor_loss(data.observations)), rel=0.03, abs=1e-3)


def test_actor_loss_leaves_the_critic_without_gradients():
    model = warmed_up_model(td3__precision="bf16")
    model.critic.optimizer.zero_grad()
    BF16Update(model.policy).actor_loss(model.replay_buffer.sample(8).observations).backward()
    assert all(p.grad is None for p in model.critic.parameters())
    assert all(p.grad is not None for p in model.actor.parameters())


def test_policies_of_another_shape_are_refused():
    config = make_train_config("smoke", td3__precision="bf16")
    model = build_model(config, make_vec_env(config))
    model.policy.activation_fn = torch.nn.Tanh
    with pytest.raises(ValueError, match="ReLU"):
        BF16Update(model.policy)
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
