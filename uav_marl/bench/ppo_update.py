"""PPO training transitions/s: SB3's PPO (the default, fp32) against our flat update paths (issue 23).

Every model is the quick preset's centralized PPO (8 worlds, rollouts of 256 steps, so 2,048
transitions, 10 epochs of minibatch 512, 3 x 256 networks; another preset for a smoke check) on one
intra-op thread, built with the same seed. Each collects and trains on one rollout untimed
(first-call allocations), then every repeat lets each model in turn ``learn`` `rollouts` more
rollouts (collecting and training, what a training run does between evaluations) on the thread's
CPU clock (the environment runs in the same thread; time spent descheduled by other load is not
counted), the minibatch updates timed apart. The table has the median rates and the median over
repeats of each rate over SB3's in the same repeat (the machine's speed drifts between repeats;
within one it moves every model alike).
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm

from uav_marl.bench.timing import machine_description, median_ratio
from uav_marl.bench.writer import write_benchmarks
from uav_marl.provenance import cpu_model
from uav_marl.tables import markdown_table
from uav_marl.train.algorithms import build_model
from uav_marl.train.config import make_train_config
from uav_marl.train.envs import make_vec_env

SB3 = "SB3's PPO, fp32 (the default)"

VARIANTS: dict[str, dict[str, Any]] = {
    SB3: {},
    "fp32 + fused Adam": {"ppo__fused_optimizer": True},
    "fp32 flat": {"ppo__flat_update": True},
    "fp32 flat + fused Adam": {"ppo__flat_update": True, "ppo__fused_optimizer": True},
    "bf16 (flat) + fused Adam": {"ppo__precision": "bf16", "ppo__fused_optimizer": True},
}
"""The update paths by label: training-config overrides of the quick preset's centralized PPO."""


class _TimedTrain:
    """Adds the thread CPU time of every ``train()`` of `model` to `seconds`."""

    def __init__(self, model: BaseAlgorithm) -> None:
        self.train, self.seconds = model.train, 0.0
        model.train = self  # the instance attribute hides the class's train

    def __call__(self) -> None:
        start = time.thread_time()
        self.train()
        self.seconds += time.thread_time() - start


def ppo_update_rates(rollouts: int = 2, repeats: int = 5, variants: dict[str, dict[str, Any]] | None = None,
                     preset: str = "quick") -> list[dict[str, Any]]:
    """Training transitions/s (collect and train) and minibatch updates/s of each of `variants`
    (default `VARIANTS`; the first is the reference of the ratios), medians of `repeats` interleaved
    runs of `rollouts` rollouts each, and each one's median per-repeat ratios to the reference
    ('x reference': of the transitions/s, 'updates x reference': of the minibatch updates/s), on
    centralized PPO of the training `preset`."""
    torch.set_num_threads(1)
    variants = VARIANTS if variants is None else variants
    models, timers = {}, {}
    for label, overrides in variants.items():
        config = make_train_config(preset, run__algo="ppo", run__mode="centralized", **overrides)
        models[label] = build_model(config, make_vec_env(config))
        timers[label] = _TimedTrain(models[label])
        models[label].learn(models[label].n_steps * models[label].n_envs, progress_bar=False)
    loop: dict[str, list[float]] = {label: [] for label in models}
    update: dict[str, list[float]] = {label: [] for label in models}
    for _ in range(repeats):
        for label, model in models.items():
            transitions = rollouts * model.n_steps * model.n_envs
            trained, start = timers[label].seconds, time.thread_time()
            model.learn(transitions, progress_bar=False, reset_num_timesteps=False)
            loop[label].append(time.thread_time() - start)
            update[label].append(timers[label].seconds - trained)
    reference = next(iter(models))
    rows = []
    for label, model in models.items():
        transitions = rollouts * model.n_steps * model.n_envs
        minibatches = rollouts * model.n_epochs * -(-model.n_steps * model.n_envs // model.batch_size)
        shares = [u / t for u, t in zip(update[label], loop[label], strict=True)]
        rows.append({"update": label, "transitions/s": transitions / statistics.median(loop[label]),
                     "x reference": median_ratio(loop[reference], loop[label]),
                     "updates' share of the time": statistics.median(shares),
                     "minibatch updates/s": minibatches / statistics.median(update[label]),
                     "updates x reference": median_ratio(update[reference], update[label])})
    return rows


def run_ppo_update(out: str | os.PathLike = "BENCHMARKS.md", rollouts: int = 2, repeats: int = 5,
                   preset: str = "quick") -> str:
    """Measure `ppo_update_rates` and write the 'ppo-update' block of `out`; returns it."""
    rows = ppo_update_rates(rollouts, repeats, preset=preset)
    config = make_train_config(preset, run__algo="ppo", run__mode="centralized")
    ppo = config.ppo
    body = "\n\n".join([
        f"Machine: {machine_description()}; bf16 matmul units: {bf16_units()}",
        f"The {preset} preset's centralized PPO ({config.run.num_worlds} worlds, "
        f"{ppo.n_steps * config.run.num_worlds:,} transitions a rollout, {ppo.n_epochs} epochs of minibatch "
        f"{ppo.batch_size}, {ppo.hidden_layers} x {ppo.hidden_units}), one torch thread; {rollouts} rollouts "
        f"(collect and train) per timing (thread CPU time), medians of {repeats} interleaved repeats (the ratios: "
        "medians of the per-repeat ratios).",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="ppo-update")
    return body


def bf16_units() -> str:
    """The CPU's bf16 matmul extensions (AMX, AVX-512 BF16) from /proc/cpuinfo, or 'none'."""
    try:
        with open("/proc/cpuinfo") as info:
            flags = next((line.split(":", 1)[1].split() for line in info if line.startswith("flags")), [])
    except OSError:
        return f"unknown ({cpu_model()})"
    return ", ".join(flag for flag in ("amx_bf16", "avx512_bf16") if flag in flags) or "none"
