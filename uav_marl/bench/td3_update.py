"""TD3 gradient updates/s: plain SB3 TD3 (fp32) against our TD3's update paths.

Every model has the paper's networks (3 x 256, actor and twin critics), batch 256 and one
intra-op thread, and trains on a replay buffer that it filled itself from the centralized env
(same seed, so the same transitions). Each repeat times every model's ``train(gradient_steps=N)``
in turn, in the same process, on the thread's CPU clock (one torch thread does all the work, and
time spent descheduled by other load is not counted); the table has the median rates and the
median over repeats of each rate over plain SB3's in the same repeat (the machine's speed drifts
between repeats; within one it moves every model alike).
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any

import torch
from stable_baselines3 import TD3

from uav_marl.bench.timing import machine_description, median_ratio
from uav_marl.bench.writer import write_benchmarks
from uav_marl.tables import markdown_table
from uav_marl.train.algorithms import build_model
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env

VARIANTS: dict[str, dict[str, Any]] = {
    "ours, fp32 (SB3's update + clipping)": {},
    "ours, fp32 + fused Adam": {"td3__fused_optimizer": True},
    "ours, fp32 flat": {"td3__flat_update": True},
    "ours, fp32 flat + fused Adam": {"td3__flat_update": True, "td3__fused_optimizer": True},
    "ours, bf16 (flat)": {"td3__precision": "bf16"},
    "ours, bf16 (flat) + fused Adam": {"td3__precision": "bf16", "td3__fused_optimizer": True},
}
"""Our update paths by label: training-config overrides."""


def _filled(model: Any, warmup: int) -> Any:
    model.learn(warmup, progress_bar=False)  # learning_starts = warmup: collects, does not train
    model.train(gradient_steps=10, batch_size=model.batch_size)  # first-call allocations out of the timing
    return model


def td3_update_rates(updates: int = 300, repeats: int = 5, warmup: int = 4096) -> list[dict[str, Any]]:
    """Updates/s of plain SB3 TD3 and of each of our `VARIANTS` (medians of `repeats` interleaved
    runs, on replay buffers of `warmup` transitions) and each one's median per-repeat ratio to plain SB3."""
    torch.set_num_threads(1)
    settings = {"run__num_worlds": 8, "td3__warmup_steps": warmup, "td3__buffer_size": 20_000}
    base = make_train_config("paper", **settings)
    td3 = base.td3
    plain = TD3("MlpPolicy", make_vec_env(base), learning_rate=td3.learning_rate, buffer_size=td3.buffer_size,
                learning_starts=warmup, batch_size=td3.batch_size, tau=td3.tau, gamma=td3.gamma,
                policy_delay=td3.policy_delay, target_policy_noise=td3.target_noise,
                target_noise_clip=td3.target_noise_clip,
                policy_kwargs={"net_arch": [td3.hidden_units] * td3.hidden_layers}, seed=0, device="cpu")
    models = {"plain SB3 TD3, fp32": _filled(plain, warmup)}
    for label, overrides in VARIANTS.items():
        config = make_train_config("paper", **settings, **overrides)
        models[label] = _filled(build_model(config, make_vec_env(config)), warmup)
    seconds: dict[str, list[float]] = {label: [] for label in models}
    for _ in range(repeats):
        for label, model in models.items():
            start = time.thread_time()
            model.train(gradient_steps=updates, batch_size=td3.batch_size)
            seconds[label].append(time.thread_time() - start)
    plain = seconds["plain SB3 TD3, fp32"]
    return [{"update": label, "updates/s": updates / statistics.median(times),
             "x plain SB3": median_ratio(plain, times)} for label, times in seconds.items()]


def run_td3_update(out: str | os.PathLike = "BENCHMARKS.md", updates: int = 300, repeats: int = 5,
                   warmup: int = 4096) -> str:
    """Measure `td3_update_rates` and write the 'td3-update' block of `out`; returns it."""
    rows = td3_update_rates(updates, repeats, warmup)
    body = "\n\n".join([
        f"Machine: {machine_description()}",
        f"Networks 3 x 256, batch 256, one torch thread; {updates} updates per timing (thread CPU time), "
        f"medians of {repeats} interleaved repeats (the ratio: the median of the per-repeat ratios).",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="td3-update")
    return body
