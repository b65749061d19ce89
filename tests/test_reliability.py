"""Reliability: configs round-trip and refuse extremes early; no NaN anywhere; determinism on every
face; runs survive SIGKILL and detect corrupted checkpoints."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uav_marl import ConfigError, World, make_config, parallel_env
from uav_marl.train.checkpoint import CheckpointError, read_manifest
from uav_marl.train.config import load_train_config, make_train_config, save_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.runner import Trainer, resume, train
from uav_marl.wrappers import BatchedVecEnv, CentralizedEnv, supersuit_vec_env

# --- config files ---------------------------------------------------------------------------------


def test_unknown_keys_in_files_suggest_the_closest_name(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("wind:\n  constant_sped: 3.0\n")
    with pytest.raises(ConfigError, match=re.escape("unknown key 'wind.constant_sped'; did you mean 'constant_speed'")):
        make_config(path)
    path.write_text("run:\n  algoo: td3\n")
    with pytest.raises(ConfigError, match="did you mean 'algo'"):
        make_train_config(path)


@pytest.mark.parametrize("preset", ["paper", "quick", "smoke"])
def test_a_saved_run_config_loads_back_identical(tmp_path, preset):
    config = make_train_config(preset, env="gps_denied", run__algo="ppo", env__wind="gust")
    save_train_config(config, tmp_path / "config.yaml")
    assert load_train_config(tmp_path / "config.yaml") == config


# --- no NaN or inf, over random valid configurations -----------------------------------------------

CONFIGS = st.fixed_dictionaries({
    "n_uavs": st.integers(1, 6),
    "hotspots__ues_per_hotspot": st.integers(1, 50),
    "hotspots__radius": st.sampled_from([1e-6, 5.0, 50.0]),
    "wind__constant_speed": st.floats(0.0, 30.0),
    "wind__turbulence_std": st.floats(0.0, 5.0),
    "channel__model": st.sampled_from(["uma", "uma_av"]),
    "channel__los": st.sampled_from(["consistent", "always", "never", "expected"]),
    "channel__shadowing": st.booleans(),
    "channel__fading": st.booleans(),
    "channel__fading_sampler": st.sampled_from(["iid", "trace"]),
    "observation__aoa_noise_deg": st.sampled_from([0.0, 10.0]),
    "observation__position_source": st.sampled_from(["gps", "dead_reckoning"]),
    "uavs__wind_coupling": st.sampled_from(["kinematic", "drag"]),
    "reward__kind": st.sampled_from(["sigmoid", "r_fair", "sum_rate", "local"]),
})
STARTS = st.sampled_from(["random", "corners", "coinciding", "above_ues"])


def start_positions(kind, config, rng):
    world = config.world
    n = config.n_uavs
    if kind == "corners":
        corners = np.array([[world.x_min, world.y_min], [world.x_max, world.y_max], [world.x_min, world.y_max],
                            [world.x_max, world.y_min]])
        return corners[np.arange(n) % 4]
    if kind == "coinciding":
        return np.repeat(rng.uniform([world.x_min, world.y_min], [world.x_max, world.y_max])[None], n, axis=0)
    if kind == "above_ues":  # right above the hotspot centres (with a tiny radius: above the UEs)
        return np.array(config.hotspots.centres)
    return None


def finite(value):
    if isinstance(value, dict):
        return all(finite(v) for v in value.values())
    return bool(np.all(np.isfinite(np.asarray(value, dtype=float))))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=CONFIGS, start=STARTS, seed=st.integers(0, 2**31 - 1),
       actions=st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=8))
def test_envs_never_emit_nan_or_inf(overrides, start, seed, actions):
    config = make_config(max_cycles=12, **overrides)
    env = parallel_env(config)
    rng = np.random.default_rng(seed)
    positions = start_positions(start, config, rng)
    obs, infos = env.reset(seed=seed, options=None if positions is None else {"uav_positions": positions})
    assert finite(obs) and finite(infos)
    step = 0
    while env.agents:
        a = actions[step % len(actions)]
        obs, rewards, _, _, infos = env.step({agent: np.array(a) for agent in env.agents})
        assert finite(obs) and finite(rewards) and finite(infos)
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o)
        step += 1


@settings(max_examples=25, deadline=None)
@given(field=st.sampled_from([("hotspots__ues_per_hotspot", 1000), ("n_uavs", 16), ("channel__n_prb", 275),
                              ("episode__max_steps", 1_000_000), ("wind__constant_speed", 50.0),
                              ("hotspots__speed", 100.0), ("world__dt", 60.0), ("uavs__r_max", 1000.0),
                              ("channel__noise_dbm_per_mhz", -200.0), ("channel__tx_power_dbm", 70.0),
                              ("observation__aoa_noise_deg", 180.0), ("reward__slope", 100.0)]),
       batch=st.sampled_from([1, 64, 1024]))
def test_extreme_settings_work_or_are_refused_up_front(field, batch):
    name, value = field
    try:
        config = make_config(**{name: value, **({"n_uavs": 16} if name == "hotspots__ues_per_hotspot" else {})})
        world = World(config, batch_size=batch)
    except ConfigError as err:
        assert str(err)  # refused with a message, before any step
        return
    step = world.reset(seed=0)
    for _ in range(2):
        step = world.step(np.zeros((batch, config.n_uavs, 2)))
    assert np.isfinite(step.observation).all() and np.isfinite(step.reward).all() and np.isfinite(step.r_fair).all()


def test_memory_refusal_names_the_settings():
    with pytest.raises(ConfigError, match=r"batch_size=4096, episode.max_steps=256, 5000 UEs"):
        World(make_config(n_uavs=10, hotspots__ues_per_hotspot=500, channel__n_prb=100), batch_size=4096)


# --- determinism on every face ---------------------------------------------------------------------


def vec_episode(make):
    venv = make()
    venv.seed(17)
    out = [venv.reset()]
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, *venv.action_space.shape)))
        out += [obs, rewards, dones, [sorted(i) for i in infos]]
    return out


@pytest.mark.parametrize("make", [
    lambda: BatchedVecEnv(num_worlds=3, layout="centralized", max_cycles=8),
    lambda: BatchedVecEnv(num_worlds=3, layout="shared", max_cycles=8),
    lambda: supersuit_vec_env(num_worlds=2, max_cycles=8),
])
def test_vector_envs_are_deterministic(make):
    first, second = vec_episode(make), vec_episode(make)
    for a, b in zip(first, second, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)) if isinstance(a, list) \
            else np.array_equal(a, b)


def test_centralized_env_is_deterministic():
    def episode():
        env = CentralizedEnv()
        out = [env.reset(seed=9)[0]]
        rng = np.random.default_rng(1)
        truncated = False
        while not truncated:
            obs, reward, _, truncated, info = env.step(rng.uniform(-1, 1, 6))
            out += [obs, reward, info["r_fair"], info["ue_rate_mbps"]]
        return out

    for a, b in zip(episode(), episode(), strict=True):
        assert np.array_equal(a, b)


# --- crash-safe runs --------------------------------------------------------------------------------


def run_rows(run_dir, kind="train"):
    return pd.read_csv(run_dir / "metrics" / f"{kind}.csv").drop(columns=["wall_seconds"])


@pytest.mark.slow
def test_sigkill_at_a_random_point_then_resume(tmp_path):
    config = make_train_config("smoke", run__episodes=16, run__checkpoint_every_episodes=4,
                               env__episode__max_steps=32)
    reference = train(config, tmp_path / "reference")
    save_train_config(config, tmp_path / "config.yaml")
    run_dir = tmp_path / "killed"
    command = [sys.executable, "-m", "uav_marl.cli", "train", "--preset", str(tmp_path / "config.yaml"),
               "--run-dir", str(run_dir)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (run_dir / "manifest.json").exists():
        time.sleep(0.05)
    manifest = run_dir / "manifest.json"
    while time.time() < deadline and (not manifest.exists() or not read_manifest(manifest)["checkpoints"]):
        time.sleep(0.05)
    time.sleep(np.random.default_rng().uniform(0.0, 1.0))  # a random point after the first checkpoint
    process.send_signal(signal.SIGKILL)
    process.wait()
    if read_manifest(manifest).get("finished"):
        pytest.skip("the run finished before the kill landed")
    logged = len(pd.read_csv(run_dir / "metrics" / "train.csv"))
    saved = read_manifest(manifest)["checkpoints"][-1]["episodes"]
    assert logged - saved <= config.run.checkpoint_every_episodes + config.run.num_worlds
    resume(run_dir)
    for kind in ("train", "eval"):
        rows = run_rows(run_dir, kind)
        assert not rows.duplicated().any()
        pd.testing.assert_frame_equal(rows, run_rows(reference, kind))
    assert list(run_rows(run_dir)["episode"]) == list(range(1, 17))


def test_a_corrupted_checkpoint_is_reported_and_not_loaded(tmp_path, capsys):
    config = make_train_config("smoke", run__episodes=6, run__checkpoint_every_episodes=2, run__keep_checkpoints=3)
    train(config, tmp_path / "run")
    entries = read_manifest(tmp_path / "run" / "manifest.json")["checkpoints"]
    latest = tmp_path / "run" / "checkpoints" / entries[-1]["name"] / "model.zip"
    latest.write_bytes(latest.read_bytes()[:100])  # truncated
    skipping = Trainer.resume(tmp_path / "run")
    entry = skipping._latest_valid_checkpoint()
    assert entry["name"] == entries[-2]["name"]
    assert "corrupted or truncated" in capsys.readouterr().err
    for e in entries:
        (tmp_path / "run" / "checkpoints" / e["name"] / "state.json").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="no valid checkpoint"):
        Trainer.resume(tmp_path / "run")._latest_valid_checkpoint()
    final = tmp_path / "run" / "final_model.zip"
    final.write_bytes(final.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_policy(tmp_path / "run")


def test_results_are_written_atomically(tmp_path, monkeypatch):
    from uav_marl.config import atomic_write_text

    target = tmp_path / "result.csv"
    atomic_write_text(target, "old\n")

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        atomic_write_text(target, "new\n")
    assert target.read_text() == "old\n" and list(tmp_path.iterdir()) == [target]
