"""Training: smoke runs of every algorithm x mode, clipping, the noise schedule, resume, determinism."""

from __future__ import annotations

import os
import signal
import threading
from typing import ClassVar

import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.noise import VectorizedActionNoise

from uav_marl.evaluation import run_episodes
from uav_marl.train.algorithms import ExplorationSchedule, build_model, update_cadence
from uav_marl.train.algorithms.td3_model import ClippedAdam, ControllerWarmup, PaperTD3
from uav_marl.train.config import load_train_config, make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.learners import EpisodeRecorder
from uav_marl.train.policy import TrainedPolicy, load_policy
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer, load_run_model, resume, train

pytestmark = pytest.mark.slow


def metrics(run_dir, kind):
    return pd.read_csv(run_dir / "metrics" / f"{kind}.csv").drop(columns=["wall_seconds"])


@pytest.mark.parametrize(("algo", "mode", "vec_env"), [
    ("td3", "centralized", "native"), ("td3", "shared", "native"), ("ppo", "centralized", "native"),
    ("ppo", "shared", "native"), ("td3", "shared", "supersuit"), ("ppo", "centralized", "dummy"),
])
def test_smoke_run_trains_writes_reloads_and_evaluates(tmp_path, algo, mode, vec_env):
    config = make_train_config("smoke", run__algo=algo, run__mode=mode, run__vec_env=vec_env)
    run_dir = train(config, tmp_path / "run")
    for name in ("config.yaml", "manifest.json", "metrics/train.csv", "metrics/eval.csv", "final_model.zip"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    assert len(list((run_dir / "checkpoints").iterdir())) == config.run.keep_checkpoints
    assert load_train_config(run_dir / "config.yaml") == config
    train_rows = metrics(run_dir, "train")
    assert list(train_rows["episode"]) == list(range(1, config.run.episodes + 1))
    eval_rows = metrics(run_dir, "eval")
    assert set(eval_rows["scenario"]) == {"eval-a", "eval-b"}
    np.random.seed(12345)
    torch.manual_seed(12345)
    before = np.random.get_state()[1].copy(), torch.get_rng_state()
    policy = load_policy(run_dir)  # SB3's load seeds the global generators; ours puts them back
    assert np.array_equal(np.random.get_state()[1], before[0]) and torch.equal(torch.get_rng_state(), before[1])
    assert isinstance(policy, TrainedPolicy) and policy.mode == mode
    rows, _ = run_episodes(policy, config.env, "eval-a", episodes=2)
    assert len(rows) == 2 and all(np.isfinite(r["r_fair"]) for r in rows)


def test_same_seed_same_metrics(tmp_path):
    config = make_train_config("smoke")
    first, second = train(config, tmp_path / "a"), train(config, tmp_path / "b")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(first, kind), metrics(second, kind))
    other = train(make_train_config("smoke", run__seed=1), tmp_path / "c")
    assert not metrics(first, "train").equals(metrics(other, "train"))


class RecordingAdam(ClippedAdam):
    """ClippedAdam that also records the gradient norm left after clipping."""

    records: ClassVar[list[tuple[float, float]]] = []

    def step(self, closure=None):
        result = super().step(closure)
        grads = [p.grad for group in self.param_groups for p in group["params"] if p.grad is not None]
        after = float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])))
        RecordingAdam.records.append((self.last_grad_norm, after))
        return result


def test_gradient_clipping_is_active_on_actor_and_critics():
    config = make_train_config("smoke", env__reward__kind="r_fair")  # large rewards -> large gradients
    venv = make_vec_env(config)
    model = build_model(config, venv)
    assert isinstance(model.actor.optimizer, ClippedAdam) and isinstance(model.critic.optimizer, ClippedAdam)
    kwargs = dict(model.policy_kwargs, optimizer_class=RecordingAdam)
    model = PaperTD3("MlpPolicy", venv, learning_starts=32, batch_size=32, policy_kwargs=kwargs, seed=0,
                     train_freq=(1, "step"), gradient_steps=2, device="cpu")
    RecordingAdam.records.clear()
    model.learn(200)
    before, after = np.array(RecordingAdam.records).T
    assert (before > 1.0).sum() > 20  # clipping had work to do ...
    assert after[before > 1.0].max() <= 1.0 + 1e-5  # ... and the clipped norm never exceeds 1.0
    np.testing.assert_allclose(after[before <= 1.0], before[before <= 1.0], rtol=1e-4)


def test_exploration_schedule_shapes():
    linear = ExplorationSchedule(0.2, 0.05, "linear", 0.5, 1000)
    assert [linear(s) for s in (0, 250, 500, 900)] == pytest.approx([0.2, 0.125, 0.05, 0.05])
    exponential = ExplorationSchedule(0.2, 0.05, "exponential", 0.5, 1000)
    assert exponential(250) == pytest.approx(0.1) and exponential(1000) == pytest.approx(0.05)
    assert ExplorationSchedule(0.2, 0.05, "constant", 0.5, 1000)(800) == 0.2


def test_exploration_noise_follows_its_schedule_during_training(tmp_path):
    config = make_train_config("smoke", run__episodes=8, td3__exploration_decay_fraction=1.0)
    run_dir = train(config, tmp_path / "run")
    rows = metrics(run_dir, "train")
    schedule = ExplorationSchedule.from_config(config.td3, config.total_steps)
    np.testing.assert_allclose(rows["exploration_sigma"], [schedule(s) for s in rows["env_steps"]])
    assert rows["exploration_sigma"].is_monotonic_decreasing and rows["exploration_sigma"].iloc[0] < 0.2
    model, _ = load_run_model(run_dir)
    noise = model.action_noise
    noises = noise.noises if isinstance(noise, VectorizedActionNoise) else [noise]
    assert all(n.sigma == pytest.approx(schedule(model.num_timesteps)) for n in noises)


def test_update_to_data_cadence():
    config = make_train_config("smoke")
    assert update_cadence(config.td3.__class__(update_to_data=0.25), 8, 256) == (1, 2)
    assert update_cadence(config.td3.__class__(update_to_data=0.25), 1, 256) == (4, 1)
    with pytest.warns(UserWarning, match="realised as 0.5"):
        assert update_cadence(config.td3.__class__(update_to_data=0.3), 1, 256) == (2, 1)  # a divisor of 256
    assert update_cadence(config.td3.__class__(update_to_data=2.0), 3, 256) == (1, 6)


def test_n_step_returns_use_sb3_n_step_buffer():
    config = make_train_config("smoke", td3__n_step_returns=4)
    model = build_model(config, make_vec_env(config))
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (4, config.td3.gamma)
    assert not isinstance(build_model(make_train_config("smoke"), make_vec_env(config)).replay_buffer,
                          NStepReplayBuffer)


@pytest.mark.parametrize("mode", ["centralized", "shared"])
def test_controller_warmup_fills_the_buffer_with_noisy_controller_actions(mode):
    def warm_buffer(policy):
        config = make_train_config("smoke", run__mode=mode, td3__warmup_policy=policy)
        model = build_model(config, make_vec_env(config))
        model.learn(config.td3.warmup_steps, progress_bar=False)
        buffer = model.replay_buffer
        return config, buffer.observations[:buffer.pos], buffer.actions[:buffer.pos]

    config, observations, actions = warm_buffer("aoa_follow")
    observations = observations.reshape(-1, observations.shape[-1])
    controller = ControllerWarmup(config.env, noise=0.0)(observations, np.random.default_rng(0)).clip(-1, 1)
    assert np.abs(actions).max() <= 1.0
    assert np.abs(actions.reshape(controller.shape) - controller).mean() < 0.25  # about the noise's 0.24
    _, _, uniform = warm_buffer("uniform")
    assert np.abs(uniform.reshape(controller.shape) - controller).mean() > 0.6
    np.testing.assert_array_equal(warm_buffer("aoa_follow")[2], actions)  # same seed, same warm-up


@pytest.mark.parametrize(("algo", "extra", "stop_signal"), [
    ("td3", {}, signal.SIGINT), ("ppo", {}, signal.SIGTERM), ("td3", {"td3__n_step_returns": 3}, signal.SIGINT),
    ("td3", {"td3__precision": "bf16", "td3__fused_optimizer": True}, signal.SIGINT),
    ("td3", {"td3__flat_update": True}, signal.SIGTERM),
    ("td3", {"td3__warmup_policy": "aoa_follow", "td3__warmup_steps": 96}, signal.SIGINT)])  # resumed mid-warm-up
def test_interrupt_and_resume_continue_exactly(tmp_path, monkeypatch, algo, extra, stop_signal):
    config = make_train_config("smoke", run__algo=algo, run__episodes=8, run__checkpoint_every_episodes=4, **extra)
    reference = train(config, tmp_path / "reference")

    original = EpisodeRecorder._on_step
    sent = []

    def interrupt_once(self):
        if self.episodes >= 2 and not sent:  # Ctrl-C or SIGTERM at the start of the second chunk
            sent.append(True)
            os.kill(os.getpid(), stop_signal)
        return original(self)

    monkeypatch.setattr(EpisodeRecorder, "_on_step", interrupt_once)
    interrupted = Trainer(config, tmp_path / "interrupted")
    interrupted.train()
    assert interrupted.interrupted and not (tmp_path / "interrupted" / "final_model.zip").exists()
    partial = metrics(tmp_path / "interrupted", "train")
    assert list(partial["episode"]) == [1, 2, 3, 4]  # the chunk was finished, then checkpointed
    monkeypatch.setattr(EpisodeRecorder, "_on_step", original)
    resume(tmp_path / "interrupted")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(tmp_path / "interrupted", kind), metrics(reference, kind))


def test_a_second_ctrl_c_aborts_at_once(tmp_path, monkeypatch):
    config = make_train_config("smoke", run__episodes=8)

    def interrupt(self):
        os.kill(os.getpid(), signal.SIGINT)
        return True

    monkeypatch.setattr(EpisodeRecorder, "_on_step", interrupt)
    sigterm = signal.getsignal(signal.SIGTERM)  # SIG_DFL, or Ray's if a test before started Ray here
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) is sigterm  # both handlers put back


def test_a_stop_signal_ignored_from_the_start_stays_ignored(tmp_path, monkeypatch):
    """A job a script starts in the background (``cmd &``) starts with SIGINT ignored: a Ctrl-C
    meant for the shell does not stop it, and training leaves the signal as it found it."""
    config = make_train_config("smoke", run__episodes=8, run__checkpoint_every_episodes=4)
    original = EpisodeRecorder._on_step

    def interrupt(self):
        os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(EpisodeRecorder, "_on_step", interrupt)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        trainer = Trainer(config, tmp_path / "run")
        trainer.train()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert not trainer.interrupted and RunDir(tmp_path / "run").finished()


def test_a_stop_request_stops_a_run_that_no_signal_reaches(tmp_path, monkeypatch):
    """A study's trial trains in a Ray worker's thread, where no signal handler can be installed: a
    stop request in its run directory stops it as Ctrl-C would (the chunk, a checkpoint, no final
    model), the request is gone after, and the resumed run equals one never stopped."""
    config = make_train_config("smoke", run__algo="td3", run__episodes=8, run__checkpoint_every_episodes=8)
    reference = train(config, tmp_path / "reference")
    original = EpisodeRecorder._on_step
    run = RunDir(tmp_path / "stopped")
    sent = []

    def request_once(self):
        if self.episodes >= 2 and not sent:  # during the second chunk
            sent.append(True)
            run.request_stop("the test")
        return original(self)

    monkeypatch.setattr(EpisodeRecorder, "_on_step", request_once)
    trainer = Trainer(config, run.path)
    worker = threading.Thread(target=trainer.train)
    worker.start()
    worker.join(timeout=600)
    assert trainer.interrupted and not run.finished() and not run.stop_requested()
    assert run.checkpoint_episodes() == 4  # that chunk, then a checkpoint before the periodic one at 8
    monkeypatch.setattr(EpisodeRecorder, "_on_step", original)
    resume(run.path)
    assert run.finished() and not run.stop_requested()
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(run.path, kind), metrics(reference, kind))


def test_run_dir_is_not_overwritten(tmp_path):
    config = make_train_config("smoke")
    train(config, tmp_path / "run")
    with pytest.raises(FileExistsError, match="--resume"):
        train(config, tmp_path / "run")


def test_resuming_a_finished_run_changes_nothing(tmp_path, capsys):
    run_dir = train(make_train_config("smoke"), tmp_path / "run")
    before = (run_dir / "final_model.zip").read_bytes()
    assert resume(run_dir) == run_dir
    assert "already finished" in capsys.readouterr().err
    assert (run_dir / "final_model.zip").read_bytes() == before
