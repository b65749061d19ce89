"""Training benchmarks: TD3 gradient updates against the plain-torch baseline, and the
environment transitions per second of short quick-preset runs."""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from uav_marl.bench.plain_td3 import plain_td3_seconds
from uav_marl.train.algorithms import build_model
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import train


def td3_update_rate(updates: int = 400, repeats: int = 5) -> dict[str, Any]:
    """Gradient updates/s of our TD3 (SB3 + ClippedAdam) against `PlainTD3`, same run.

    Both use the paper's 3 x 256 networks, batch 256, clipping at 1.0 and one intra-op thread,
    on a replay buffer filled with transitions of the centralized env.
    """
    torch.set_num_threads(1)
    config = make_train_config("paper", run__num_worlds=8, td3__warmup_steps=4096, td3__buffer_size=20_000)
    venv = make_vec_env(config)
    model = build_model(config, venv)
    model.learn(4096 + 8, progress_bar=False)
    buffer = model.replay_buffer
    n = buffer.pos
    data = {"obs": buffer.observations[:n, 0], "act": buffer.actions[:n, 0], "rew": buffer.rewards[:n, :1],
            "next": buffer.next_observations[:n, 0], "done": buffer.dones[:n, :1]}
    ours, plain = [], []
    hidden = [config.td3.hidden_units] * config.td3.hidden_layers
    for _ in range(repeats):
        start = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=config.td3.batch_size)
        ours.append(time.perf_counter() - start)
        plain.append(plain_td3_seconds(data, hidden, config.td3.batch_size, updates, config.td3.max_grad_norm))
    ours_rate, plain_rate = updates / statistics.median(ours), updates / statistics.median(plain)
    return {"networks": f"3 x {config.td3.hidden_units}", "batch": config.td3.batch_size,
            "our updates/s": ours_rate, "plain torch updates/s": plain_rate, "ratio": ours_rate / plain_rate}


def training_throughput(episodes: int = 48, combos: Iterable[tuple[str, str]] = (
        ("td3", "centralized"), ("td3", "shared"), ("ppo", "centralized"), ("ppo", "shared"))) -> list[dict[str, Any]]:
    """Transitions/s of short quick-preset runs (no evaluation), measured after the warm-up."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo, mode in combos:
            config = make_train_config("quick", run__algo=algo, run__mode=mode, run__episodes=episodes,
                                       run__eval_every_episodes=10**8, run__checkpoint_every_episodes=10**8,
                                       run__progress=False, td3__warmup_steps=2048)
            run = RunDir(train(config, Path(tmp) / f"{algo}-{mode}"))
            # One row per chunk end; the rate runs from the first chunk end after the warm-up.
            frame = run.train_metrics().drop_duplicates("env_steps", keep="last")
            learning = frame[frame["env_steps"] > config.td3.warmup_steps]
            if len(learning) < 2:
                raise ValueError(f"training_throughput: {episodes} episodes leave fewer than two chunks after "
                                 "the warm-up; use more episodes")
            first, last = learning.iloc[0], learning.iloc[-1]
            rate = (last["env_steps"] - first["env_steps"]) / max(last["wall_seconds"] - first["wall_seconds"], 1e-9)
            rows.append({"algo": algo, "mode": mode, "worlds": config.run.num_worlds,
                         "envs": config.run.num_worlds * config.agents_per_world, "transitions/s": rate,
                         "episodes/min": 60 * rate / config.env.episode.max_steps / config.agents_per_world})
    return rows
