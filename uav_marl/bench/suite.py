"""The benchmark suite: every benchmark once, written into the 'suite' block of BENCHMARKS.md."""

from __future__ import annotations

import os

import torch

from uav_marl.bench.simulator import core_memory, core_step_cost, parallel_env_vs_mpe, vec_envs
from uav_marl.bench.timing import machine_description
from uav_marl.bench.training import td3_update_rate, training_throughput
from uav_marl.bench.writer import write_benchmarks
from uav_marl.tables import markdown_table


def run_suite(out: str | os.PathLike = "BENCHMARKS.md", quick: bool = False) -> str:
    """Run every benchmark, print nothing, and write the generated block of `out`; returns it."""
    torch.set_num_threads(1)  # one intra-op thread per process (SPEC section 8), as training uses
    repeats = 3 if quick else 5
    batches = (1, 16) if quick else (1, 16, 256, 1024)
    core = [core_step_cost(b, s, repeats) for b in ((1, 16) if quick else (1, 256, 1024)) for s in ("iid", "trace")]
    memory = [core_memory(16 if quick else 1024, s) for s in ("iid", "trace")]
    sections = [
        f"Machine: {machine_description()}",
        f"Medians of {repeats} repeats{' (quick: fewer repeats and sizes)' if quick else ''}.",
        "### Core step cost (per batch step; stages timed on their own)", markdown_table(core),
        "### Core memory", markdown_table(memory),
        "### ParallelEnv against mpe2 simple_spread_v3", markdown_table(parallel_env_vs_mpe(repeats)),
        "### Native batched VecEnv against the SuperSuit path (shared layout)",
        markdown_table(vec_envs(batches, repeats)),
        "### The same with the trace fading sampler on both paths",
        markdown_table(vec_envs(batches[-2:], repeats, sampler="trace")),
        "### TD3 gradient updates: our training loop against a plain torch loop",
        markdown_table([td3_update_rate(updates=50 if quick else 400, repeats=repeats)]),
        "### Training throughput at the quick preset (environment transitions per second, after warm-up)",
        markdown_table(training_throughput(episodes=32, combos=(("td3", "centralized"), ("ppo", "centralized")))
                       if quick else training_throughput(episodes=48)),
    ]
    body = "\n\n".join(sections)
    write_benchmarks(out, body)
    return body
