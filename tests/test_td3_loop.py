"""TD3's training loop: acting with the actor called directly trains as SB3's predict path does,
and the loop profiler (issue 23) accounts for the whole learning phase."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.noise import VectorizedActionNoise
from stable_baselines3.td3.policies import TD3Policy

from uav_marl.bench import td3_loop
from uav_marl.bench.td3_loop import LEARNING, PARTS, REST, UPDATE, WARMUP, PartClock, instrumented, run_td3_loop
from uav_marl.bench.writer import markers
from uav_marl.train.algorithms import build_model
from uav_marl.train.algorithms.td3_model import PaperTD3, PaperTD3Policy, ScheduledNormalNoise, draw_noise
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.runner import train

pytestmark = pytest.mark.slow

FAST = {"td3__precision": "bf16", "td3__fused_optimizer": True, "td3__flush_denormal": True}


def metrics(run_dir, kind):
    return pd.read_csv(run_dir / "metrics" / f"{kind}.csv").drop(columns=["wall_seconds"])


def saved_state(run_dir):
    """The final model's parameters and optimizer states, tensor by tensor."""
    with zipfile.ZipFile(run_dir / "final_model.zip") as archive:
        return {name: torch.load(io.BytesIO(archive.read(name)), weights_only=True)
                for name in ("policy.pth", "actor.optimizer.pth", "critic.optimizer.pth")}


def assert_same_tensors(first, second, where=""):
    if isinstance(first, torch.Tensor):
        assert torch.equal(first, second), where
    elif isinstance(first, dict):
        assert first.keys() == second.keys(), where
        for key in first:
            assert_same_tensors(first[key], second[key], f"{where}/{key}")
    elif isinstance(first, (list, tuple)):
        assert len(first) == len(second), where
        for index, (a, b) in enumerate(zip(first, second, strict=True)):
            assert_same_tensors(a, b, f"{where}[{index}]")
    else:
        assert first == second, where


@pytest.fixture
def sb3_per_step_path(monkeypatch):
    """PaperTD3 as it was before the loop was trimmed: acting and evaluating through SB3's
    ``predict``, drawing its action noise per env, switching to training mode before every update,
    and its policy walking its modules at every switch."""
    sample_action, update = PaperTD3._sample_action, PaperTD3.train

    def predict_action(self, learning_starts, action_noise=None, n_envs=1):
        if self.num_timesteps < learning_starts:  # the warm-up's actions are PaperTD3's either way
            return sample_action(self, learning_starts, action_noise, n_envs)
        return TD3._sample_action(self, learning_starts, action_noise, n_envs)

    def train_in_training_mode(self, gradient_steps, batch_size=100):
        self.policy.set_training_mode(True)
        update(self, gradient_steps, batch_size)

    def use() -> None:
        monkeypatch.setattr(PaperTD3, "_sample_action", predict_action)
        monkeypatch.setattr(PaperTD3, "train", train_in_training_mode)
        monkeypatch.setattr(PaperTD3Policy, "set_training_mode", TD3Policy.set_training_mode)
        monkeypatch.setattr(PaperTD3, "predict", TD3.predict)

    return use


@pytest.mark.parametrize(("mode", "overrides"), [
    ("centralized", FAST), ("centralized", {"td3__warmup_policy": "aoa_follow", **FAST}), ("shared", FAST),
    ("centralized", {}),
], ids=["fast", "fast-aoa_follow-warmup", "shared-fast", "fp32-sb3-update"])
def test_the_trimmed_loop_trains_bit_for_bit_as_sb3s_per_step_path(tmp_path, sb3_per_step_path, mode, overrides):
    config = make_train_config("smoke", run__mode=mode, run__episodes=8, **overrides)
    ours = train(config, tmp_path / "ours")
    sb3_per_step_path()
    reference = train(config, tmp_path / "sb3")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(ours, kind), metrics(reference, kind))
    assert_same_tensors(saved_state(ours), saved_state(reference))


def test_predict_on_a_batch_is_sb3s_predict():
    config = make_train_config("smoke", td3__warmup_steps=8)
    model = build_model(config, make_vec_env(config))
    model.learn(16, progress_bar=False)
    observations = model._last_obs
    wide = np.repeat(observations, 2, axis=1)[:, ::2]  # the same values, not contiguous
    for batch in (observations, observations.astype(np.float64), wide, observations[:1]):
        ours, state = model.predict(batch, deterministic=True)
        assert state is None and np.array_equal(ours, TD3.predict(model, batch, deterministic=True)[0])
    single = observations[0]  # not a batch: SB3's path
    assert np.array_equal(model.predict(single)[0], TD3.predict(model, single)[0])


def test_the_profile_accounts_for_the_whole_learning_phase(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    originals = {part: part.owner.__dict__.get(part.name) for part in PARTS}
    body = run_td3_loop(out, episodes=8, preset="smoke", vector_steps=4, repeats=1)
    assert {part: part.owner.__dict__.get(part.name) for part in PARTS} == originals  # unwrapped again
    table = pd.read_csv(io.StringIO(body.split("\n\n")[2]), sep="|", skipinitialspace=True).iloc[1:]
    parts = [label.strip() for label in table.iloc[:, 1]]
    assert parts == list(dict.fromkeys([part.label for part in PARTS] + [REST]))
    assert markers("td3-loop")[0] in out.read_text() and "| update share of the loop (wall) |" in body


class FakeTime:
    """Stands in for the module `time` in the profiler: both clocks move only when told."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        return self.now

    thread_time = perf_counter


def test_the_clock_charges_each_part_without_the_parts_it_calls(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(td3_loop, "time", fake)
    clock = PartClock()
    outer, inner, update = PARTS[0], PARTS[1], next(part for part in PARTS if part.label == UPDATE)
    whole = next(part for part in PARTS if part.whole)

    def spend(seconds):
        fake.now += seconds

    timed_inner = clock.wrap(inner, lambda: spend(2.0))
    spend(5.0)  # the warm-up
    clock.wrap(update, lambda model: spend(1.0))(object())  # the first update starts the learning phase
    clock.wrap(outer, lambda: (spend(1.0), timed_inner(), spend(0.5)))()
    clock.wrap(whole, lambda: (spend(1.0), timed_inner()))()  # keeps what it calls
    spend(0.25)
    clock.stop()
    assert clock.wall == clock.cpu
    assert clock.wall == {(WARMUP, REST): 5.0, (LEARNING, UPDATE): 1.0, (LEARNING, outer.label): 1.5,
                          (LEARNING, inner.label): 2.0, (LEARNING, whole.label): 3.0, (LEARNING, REST): 0.25}
    assert clock.calls[LEARNING, inner.label] == 1 and clock.calls[LEARNING, whole.label] == 1


def test_instrumented_puts_the_originals_back_after_an_error():
    originals = {part: part.owner.__dict__.get(part.name) for part in PARTS}
    with pytest.raises(RuntimeError), instrumented(PartClock()):
        raise RuntimeError
    assert {part: part.owner.__dict__.get(part.name) for part in PARTS} == originals


def test_one_draw_of_the_vectorized_noise_is_the_per_env_draws():
    noise = VectorizedActionNoise(ScheduledNormalNoise(6, 0.3), 8)
    np.random.seed(1)
    np.random.normal(size=3)  # an odd number of draws: numpy's legacy normal holds a spare value
    state = np.random.get_state()
    expected = noise()
    after = np.random.get_state()
    np.random.set_state(state)
    drawn = draw_noise(noise)
    assert drawn.dtype == expected.dtype and np.array_equal(drawn, expected)
    for a, b in zip(np.random.get_state(), after, strict=True):
        assert np.array_equal(a, b)
    noise.noises[3].sigma = 0.1  # not one std: drawn per env
    np.random.set_state(state)
    expected = noise()
    np.random.set_state(state)
    assert np.array_equal(draw_noise(noise), expected)


def test_the_policy_switches_mode_only_when_it_changes():
    config = make_train_config("smoke")
    policy = build_model(config, make_vec_env(config)).policy
    for mode in (False, False, True, True, False):
        policy.set_training_mode(mode)
        assert policy.training is mode
        assert all(module.training is mode for net in (policy.actor, policy.critic) for module in net.modules())
    assert not any(module.training for net in (policy.actor_target, policy.critic_target) for module in net.modules())
