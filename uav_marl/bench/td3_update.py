"""TD3 gradient updates/s: plain SB3 TD3 (fp32) against our TD3's update paths.

Every model has the paper's networks (3 x 256, actor and twin critics), batch 256 and one
intra-op thread, and trains on a replay buffer that it filled itself from the centralized env
(same seed, so the same transitions), then makes `settle` updates untimed: after some hundred
updates Adam's first moments of parameters whose gradients stay zero (dead ReLU units) decay into
the subnormal range, which slows the arithmetic on them, and training spends nearly all its updates
in that state. Each repeat times every model's ``train(gradient_steps=N)``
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
from uav_marl.train.algorithms.td3_model import denormals_flushed
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env

VARIANTS: dict[str, dict[str, Any]] = {
    "ours, fp32 (SB3's update + clipping)": {},
    "ours, fp32 + fused Adam": {"td3__fused_optimizer": True},
    "ours, fp32 flat": {"td3__flat_update": True},
    "ours, fp32 flat + fused Adam": {"td3__flat_update": True, "td3__fused_optimizer": True},
    "ours, bf16 (flat)": {"td3__precision": "bf16"},
    "ours, bf16 (flat) + fused Adam": {"td3__precision": "bf16", "td3__fused_optimizer": True},
    "ours, bf16 (flat) + fused Adam + subnormals flushed": {"td3__precision": "bf16", "td3__fused_optimizer": True,
                                                            "td3__flush_denormal": True},
}
"""Our update paths by label: training-config overrides."""

PLAIN = "plain SB3 TD3, fp32"
PLAIN_FLUSHED = "plain SB3 TD3, fp32, subnormals flushed"


def _filled(model: Any, warmup: int, settle: int, flush: bool = False) -> Any:
    model.learn(warmup, progress_bar=False)  # learning_starts = warmup: collects, does not train
    with denormals_flushed(flush):  # (first-call allocations are out of the timing too)
        model.train(gradient_steps=settle, batch_size=model.batch_size)
    return model


def td3_update_rates(updates: int = 300, repeats: int = 5, warmup: int = 4096,
                     settle: int = 1000) -> list[dict[str, Any]]:
    """Updates/s of plain SB3 TD3 (as it is, and with subnormals flushed) and of each of our
    `VARIANTS` (medians of `repeats` interleaved runs, on replay buffers of `warmup` transitions,
    after `settle` untimed updates) and each one's median per-repeat ratio to plain SB3."""
    torch.set_num_threads(1)
    settings = {"run__num_worlds": 8, "td3__warmup_steps": warmup, "td3__buffer_size": 20_000}
    base = make_train_config("paper", **settings)
    td3 = base.td3

    def plain_td3() -> TD3:
        return TD3("MlpPolicy", make_vec_env(base), learning_rate=td3.learning_rate, buffer_size=td3.buffer_size,
                   learning_starts=warmup, batch_size=td3.batch_size, tau=td3.tau, gamma=td3.gamma,
                   policy_delay=td3.policy_delay, target_policy_noise=td3.target_noise,
                   target_noise_clip=td3.target_noise_clip,
                   policy_kwargs={"net_arch": [td3.hidden_units] * td3.hidden_layers}, seed=0, device="cpu")

    # Plain SB3 knows no flush_denormal: PLAIN_FLUSHED is flushed around its train() here.
    models = {PLAIN: _filled(plain_td3(), warmup, settle), PLAIN_FLUSHED: _filled(plain_td3(), warmup, settle, True)}
    for label, overrides in VARIANTS.items():
        config = make_train_config("paper", **settings, **overrides)
        models[label] = _filled(build_model(config, make_vec_env(config)), warmup, settle)
    seconds: dict[str, list[float]] = {label: [] for label in models}
    for _ in range(repeats):
        for label, model in models.items():
            with denormals_flushed(label == PLAIN_FLUSHED):
                start = time.thread_time()
                model.train(gradient_steps=updates, batch_size=td3.batch_size)
                seconds[label].append(time.thread_time() - start)
    plain = seconds[PLAIN]
    return [{"update": label, "updates/s": updates / statistics.median(times),
             "x plain SB3": median_ratio(plain, times)} for label, times in seconds.items()]


def run_td3_update(out: str | os.PathLike = "BENCHMARKS.md", updates: int = 300, repeats: int = 5,
                   warmup: int = 4096, settle: int = 1000) -> str:
    """Measure `td3_update_rates` and write the 'td3-update' block of `out`; returns it."""
    rows = td3_update_rates(updates, repeats, warmup, settle)
    body = "\n\n".join([
        f"Machine: {machine_description()}",
        f"Networks 3 x 256, batch 256, one torch thread; {settle} untimed updates first, then {updates} updates "
        "per timing (thread CPU time), "
        f"medians of {repeats} interleaved repeats (the ratio: the median of the per-repeat ratios).",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="td3-update")
    return body
