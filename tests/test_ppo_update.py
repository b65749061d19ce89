"""The flat PPO update (ppo.flat_update, ppo.precision = 'bf16'): SB3's update bit for bit in float32,
autograd's bit for bit with bfloat16 hidden layers; the default is SB3's PPO as it is; deterministic,
resumable exactly, and close to float32 on the same minibatch."""

from __future__ import annotations

import dataclasses
import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import PPO
from torch import nn
from torch.nn import functional as F

from uav_marl.bench.ppo_update import SB3, VARIANTS, run_ppo_update
from uav_marl.bench.writer import markers
from uav_marl.config import ConfigError
from uav_marl.study.spec import load_spec
from uav_marl.train.algorithms import build_model
from uav_marl.train.algorithms.ppo_model import PaperPPO
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.flat_ppo_update import FlatPPOUpdate
from uav_marl.train.learners import EpisodeRecorder
from uav_marl.train.runner import Trainer, load_run_model, resume, train

pytestmark = pytest.mark.slow


def rollout_model(**overrides):
    """A smoke PPO model (3 x 64 networks) with one rollout collected, not yet trained on."""
    config = make_train_config("smoke", **{"run__algo": "ppo", "ppo__hidden_layers": 3, "ppo__hidden_units": 64,
                                           **overrides})
    model = build_model(config, make_vec_env(config))
    model.train = lambda: None  # collect only (the instance attribute hides the class's train)
    model.learn(config.ppo.n_steps * model.n_envs, progress_bar=False)
    del model.train
    return model


def parameters(model):
    return [p.detach().clone() for p in model.policy.parameters()]


def train_from_same_state(model, seed):
    np.random.seed(seed)  # the minibatch permutations
    model.train()
    return parameters(model)


def assert_same_training(reference, ours, calls=3, atol=0.0):
    """Equal parameters after `calls` train() calls: bit for bit, or within `atol` where BLAS may
    take another kernel for one of the two paths' products (a one-sample minibatch)."""
    for a, b in zip(parameters(reference), parameters(ours), strict=True):
        assert torch.equal(a, b)  # same seed, same rollout: the two models start equal
    for seed in range(calls):  # later train() calls go on from the first one's views
        for a, b in zip(train_from_same_state(reference, seed), train_from_same_state(ours, seed), strict=True):
            assert torch.equal(a, b) if atol == 0 else (a - b).abs().max().item() <= atol
    assert reference._n_updates == ours._n_updates


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")  # batch 31, on purpose
@pytest.mark.parametrize("settings", [{}, {"ppo__fused_optimizer": True}, {"ppo__batch_size": 31},
                                      {"ppo__hidden_layers": 1}])
def test_flat_update_in_float32_is_sb3s_update(settings):
    # The same minibatches, losses, clip and Adam (SB3's call or the fused kernel called directly):
    # the same parameters. Batch 31 of a 32-transition rollout ends each epoch on a one-sample
    # minibatch (advantages not normalised); one hidden layer has no hidden-to-hidden layer.
    # The one-sample minibatch is bit for bit on a Skylake Xeon but not on an AMD EPYC (AVX2), where
    # BLAS takes another kernel for one of its products: the last bits differ (3e-8 after 3 calls).
    one_sample = settings.get("ppo__batch_size") == 31
    reference, ours = rollout_model(**settings), rollout_model(**settings, ppo__flat_update=True)
    assert_same_training(reference, ours, atol=1e-6 if one_sample else 0.0)
    logged = [dict(model.logger.name_to_value) for model in (reference, ours)]
    assert logged[0] == pytest.approx(logged[1], rel=1e-6 if one_sample else 1e-12)


def test_default_ppo_is_plain_sb3():
    # ppo.precision = 'fp32' without the flat update trains as SB3's own PPO class, bit for bit.
    config = make_train_config("smoke", run__algo="ppo")
    ppo = config.ppo
    layers = [ppo.hidden_units] * ppo.hidden_layers
    models = []
    for build in (lambda venv: build_model(config, venv), lambda venv: PPO(
            "MlpPolicy", venv, learning_rate=ppo.learning_rate, n_steps=ppo.n_steps, batch_size=ppo.batch_size,
            n_epochs=ppo.n_epochs, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda, clip_range=ppo.clip_range,
            ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef, max_grad_norm=ppo.max_grad_norm,
            policy_kwargs={"net_arch": {"pi": layers, "vf": layers}}, seed=config.run.seed, device="cpu",
            verbose=0)):
        model = build(make_vec_env(config))  # built and trained in turn: both draw from the global generators
        models.append(model.learn(4 * ppo.n_steps * model.n_envs, progress_bar=False))
    ours, plain = models
    assert isinstance(ours, PaperPPO) and ours._flat_update is None
    for a, b in zip(parameters(plain), parameters(ours), strict=True):
        assert torch.equal(a, b)


def _autograd_mlp(x, net, output, hidden_dtype):
    layers = [*(m for m in net.modules() if isinstance(m, nn.Linear)), output]
    for i, layer in enumerate(layers):
        if 0 < i < len(layers) - 1:
            x = F.linear(x.to(hidden_dtype), layer.weight.to(hidden_dtype), layer.bias.to(hidden_dtype))
        else:
            x = F.linear(x.float(), layer.weight, layer.bias)
        if i < len(layers) - 1:
            x = torch.tanh(x)
    return x


class AutogradBF16PPO(PaperPPO):
    """The reference: SB3's PPO losses through autograd, hidden-to-hidden layers cast to bf16."""

    def train(self):
        policy = self.policy
        self._update_learning_rate(policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        for _ in range(self.n_epochs):
            for data in self.rollout_buffer.get(self.batch_size):
                means = _autograd_mlp(data.observations, policy.mlp_extractor.policy_net, policy.action_net,
                                      torch.bfloat16)
                values = _autograd_mlp(data.observations, policy.mlp_extractor.value_net, policy.value_net,
                                       torch.bfloat16).flatten()
                distribution = policy.action_dist.proba_distribution(means, policy.log_std)
                advantages = (data.advantages - data.advantages.mean()) / (data.advantages.std() + 1e-8)
                ratio = torch.exp(distribution.log_prob(data.actions) - data.old_log_prob)
                policy_loss = -torch.min(advantages * ratio,
                                         advantages * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
                loss = (policy_loss + self.ent_coef * -torch.mean(distribution.entropy())
                        + self.vf_coef * F.mse_loss(data.returns, values))
                policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), self.max_grad_norm)
                policy.optimizer.step()
            self._n_updates += 1


@pytest.mark.parametrize("fused", [False, True])
def test_bf16_flat_update_is_autograd_through_bf16_hidden_layers(fused):
    settings = {"ppo__fused_optimizer": fused, "ppo__ent_coef": 0.01}  # the entropy term's gradient too
    reference = rollout_model(**settings)
    reference.__class__ = AutogradBF16PPO
    assert_same_training(reference, rollout_model(**settings, ppo__precision="bf16"))


def test_bf16_losses_track_float32_on_the_same_minibatch():
    models = {dtype: rollout_model() for dtype in (torch.bfloat16, torch.float32)}
    data = next(models[torch.float32].rollout_buffer.get(64))
    losses = {}
    for dtype, model in models.items():
        stats = FlatPPOUpdate(model.policy, dtype).step(data, 0.2, 0.0, 0.5, 0.5)
        losses[dtype] = (float(stats.policy_loss), float(stats.value_loss), float(stats.loss))
    for bf16, fp32 in zip(losses[torch.bfloat16], losses[torch.float32], strict=True):
        assert bf16 == pytest.approx(fp32, rel=0.03, abs=1e-3)


def test_replaced_gradients_optimizer_state_and_weights_are_noticed():
    # zero_grad(set_to_none=True) and the optimizer's load_state_dict replace what the flat update
    # views (it rebuilds its views); set_parameters() writes the weights in place (the bf16 copies
    # must follow). Training goes on as the reference's does.
    reference, ours = rollout_model(), rollout_model(ppo__precision="bf16")
    reference.__class__ = AutogradBF16PPO
    assert_same_training(reference, ours, calls=1)
    views = ours._flat_update
    for model in (reference, ours):
        model.policy.zero_grad(set_to_none=True)
        model.policy.optimizer.load_state_dict(model.policy.optimizer.state_dict())
    assert not views.is_current()
    assert_same_training(reference, ours, calls=1)
    assert ours._flat_update is not views
    other = rollout_model(run__seed=1).policy.state_dict()
    for model in (reference, ours):
        model.set_parameters({"policy": other}, exact_match=False)
    assert ours._flat_update.is_current()
    assert_same_training(reference, ours, calls=1)


def test_settings_the_flat_update_lacks_are_refused():
    model = rollout_model(ppo__flat_update=True)
    model.clip_range_vf = lambda _: 0.2
    with pytest.raises(ValueError, match="value clipping"):
        model.train()
    model.policy.activation_fn = nn.ReLU
    with pytest.raises(ValueError, match="tanh"):
        FlatPPOUpdate(model.policy)
    with pytest.raises(ValueError, match="precision"):
        PaperPPO("MlpPolicy", model.env, precision="fp16")
    with pytest.raises(ConfigError, match=r"ppo\.precision"):
        make_train_config("smoke", ppo__precision="fp16")


def metrics(run_dir, kind):
    return pd.read_csv(run_dir / "metrics" / f"{kind}.csv").drop(columns=["wall_seconds"])


def test_bf16_run_is_deterministic_reloads_as_bf16_and_resumes_exactly(tmp_path, monkeypatch):
    config = make_train_config("smoke", run__algo="ppo", run__episodes=8, run__checkpoint_every_episodes=4,
                               ppo__precision="bf16", ppo__fused_optimizer=True)
    reference, again = train(config, tmp_path / "reference"), train(config, tmp_path / "again")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(again, kind), metrics(reference, kind))
    model, _ = load_run_model(reference)
    assert isinstance(model, PaperPPO) and model.precision == "bf16"
    assert all(group["fused"] for group in model.policy.optimizer.param_groups)

    original, sent = EpisodeRecorder._on_step, []

    def interrupt_once(self):
        if self.episodes >= 2 and not sent:  # Ctrl-C at the start of the second chunk
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(EpisodeRecorder, "_on_step", interrupt_once)
    interrupted = Trainer(config, tmp_path / "interrupted")
    interrupted.train()
    assert interrupted.interrupted and not (tmp_path / "interrupted" / "final_model.zip").exists()
    monkeypatch.setattr(EpisodeRecorder, "_on_step", original)
    resume(tmp_path / "interrupted")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(tmp_path / "interrupted", kind), metrics(reference, kind))
    resumed, _ = load_run_model(tmp_path / "interrupted")
    for a, b in zip(parameters(model), parameters(resumed), strict=True):
        assert torch.equal(a, b)


def test_the_study_spec_sets_the_bf16_update_beside_comparisons_arm():
    # Its fp32 arm is comparison's ppo_centralized (so `--reuse` finds those trials); the other arm
    # differs only by the bf16 update with fused Adam.
    spec = load_spec(Path(__file__).parents[1] / "examples" / "study_specs" / "ppo_update.yaml")
    arms = {t.arm: t.config for t in spec.trials() if t.seed == 0}
    comparison = {t.arm: t.config for t in load_spec("comparison").trials() if t.seed == 0}
    assert arms["ppo_centralized"] == comparison["ppo_centralized"]
    fp32 = arms["ppo_centralized"]
    assert arms["ppo_centralized_bf16"] == dataclasses.replace(
        fp32, ppo=dataclasses.replace(fp32.ppo, precision="bf16", fused_optimizer=True))
    assert sorted(t.seed for t in spec.trials() if t.arm == "ppo_centralized") == [0, 1, 2, 3, 4]


def test_ppo_update_benchmark_times_every_path(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    body = run_ppo_update(out, rollouts=1, repeats=1, preset="smoke")
    for label in VARIANTS:
        assert f"| {label} |" in body
    assert f"| {SB3} | " in body and "| update | transitions/s | x reference |" in body
    assert markers("ppo-update")[0] in out.read_text()
