"""Benchmarks: medians of repeated timings, printed and written into BENCHMARKS.md.

Each benchmark returns rows (dicts) and a markdown table. `write_benchmarks` replaces the
block between the markers in BENCHMARKS.md and leaves the hand-written notes around it.
Timings are medians over `repeats` repeats, each long enough to swamp timer noise.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
import tracemalloc
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from uav_marl.config import atomic_write_text, make_config
from uav_marl.core import World

START_MARK = "<!-- bench:start -->"
END_MARK = "<!-- bench:end -->"
STAGES = ("mobility", "channel", "fading", "metrics", "aoa", "observation")


def seconds_per_call(fn: Callable[[], Any], repeats: int = 5, min_seconds: float = 0.2) -> float:
    """Median over `repeats` of the mean time of one call, each repeat lasting >= min_seconds."""
    fn()
    calls, start = 0, time.perf_counter()
    while calls == 0 or time.perf_counter() - start < min_seconds / 4:
        fn()
        calls += 1
    per_repeat = max(1, round(min_seconds * calls / (time.perf_counter() - start)))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(per_repeat):
            fn()
        samples.append((time.perf_counter() - start) / per_repeat)
    return statistics.median(samples)


def machine_description() -> str:
    """CPU, core count and the versions that matter for these numbers."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}, "
            f"torch {torch.__version__} ({torch.get_num_threads()} intra-op threads), "
            f"gymnasium {gymnasium.__version__}, pettingzoo {pettingzoo.__version__}, "
            f"stable-baselines3 {stable_baselines3.__version__}")


def markdown_table(rows: list[dict[str, Any]], columns: Iterable[str] | None = None) -> str:
    """Rows of dicts as a markdown table (floats with 3 significant digits or thousands)."""
    columns = list(columns or rows[0])

    def fmt(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"
        return str(value)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines)


def _stepper(world: World, actions: np.ndarray) -> Callable[[], Any]:
    def step() -> None:
        if world.t >= world.max_steps:
            world.reset()
        world.step(actions)

    return step


def core_step_cost(batch: int, sampler: str = "iid", repeats: int = 5, **overrides: Any) -> dict[str, Any]:
    """Cost of one core step (amortized resets included) and of each stage timed on its own."""
    world = World(make_config(channel__fading_sampler=sampler, **overrides), batch_size=batch)
    world.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (batch, world.n_uavs, 2))
    step_s = seconds_per_call(_stepper(world, actions), repeats)
    world.reset(seed=0)
    for _ in range(5):
        world.step(actions)
    ues = world._place_ues()
    rx, fading = world._link_power(ues), world._fading()
    sinr_db, _, _ = world._radio(rx, fading)
    aoa = world._aoa(ues)
    stages = {
        "mobility": lambda: (world._move_uavs(actions), world._place_ues()),
        "channel": lambda: (world._link_power(ues), world.channel.advance_shadowing(world.rng["shadowing"])),
        "fading": world._fading,
        "metrics": lambda: world._radio(rx, fading),
        "aoa": lambda: world._aoa(ues),
        "observation": lambda: world._observe(sinr_db, aoa),
    }
    row: dict[str, Any] = {"B": batch, "fading sampler": sampler, "step (us)": step_s * 1e6,
                           "agent-steps/s": batch * world.n_uavs / step_s}
    for name, fn in stages.items():
        row[f"{name} (us)"] = seconds_per_call(fn, repeats, min_seconds=0.1) * 1e6
    return row


def core_memory(batch: int, sampler: str = "iid") -> dict[str, Any]:
    """Peak Python-heap memory (tracemalloc) of building, resetting and stepping B worlds."""
    tracemalloc.start()
    world = World(make_config(channel__fading_sampler=sampler), batch_size=batch)
    world.reset(seed=0)
    actions = np.zeros((batch, world.n_uavs, 2))
    for _ in range(3):
        world.step(actions)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"B": batch, "fading sampler": sampler, "peak memory (MiB)": peak / 2**20}


def parallel_env_vs_mpe(repeats: int = 5) -> list[dict[str, Any]]:
    """ParallelEnv steps/s (all radio effects on) against mpe2's simple_spread_v3, same run."""
    from mpe2 import simple_spread_v3

    from uav_marl.env import parallel_env

    def runner(env) -> Callable[[], Any]:
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        actions = {a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.possible_agents}

        def step() -> None:
            if not env.agents:
                env.reset()
            env.step(actions)

        return step

    envs = {
        "mpe2 simple_spread_v3 (3 agents, continuous)": simple_spread_v3.parallel_env(
            continuous_actions=True, max_cycles=256),
        "uav_marl ParallelEnv, iid fading": parallel_env(),
        "uav_marl ParallelEnv, trace fading": parallel_env(channel__fading_sampler="trace"),
    }
    rows = [{"env": name, "steps/s": 1.0 / seconds_per_call(runner(env), repeats)} for name, env in envs.items()]
    base = rows[0]["steps/s"]
    for row in rows:
        row["x simple_spread"] = row["steps/s"] / base
    return rows


def vec_envs(batches: Iterable[int] = (1, 16, 256), repeats: int = 5, sampler: str = "iid") -> list[dict[str, Any]]:
    """Agent-steps/s of the native batched env (shared layout) and the SuperSuit path, same run."""
    from uav_marl.wrappers import BatchedVecEnv, supersuit_vec_env

    rows = []
    for batch in batches:
        row: dict[str, Any] = {"B": batch}
        for name, venv in (("native", BatchedVecEnv(num_worlds=batch, layout="shared",
                                                    channel__fading_sampler=sampler)),
                           ("SuperSuit", supersuit_vec_env(num_worlds=batch, channel__fading_sampler=sampler))):
            venv.seed(0)
            venv.reset()
            actions = np.random.default_rng(0).uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
            row[f"{name} agent-steps/s"] = venv.num_envs / seconds_per_call(lambda v=venv, a=actions: v.step(a),
                                                                            repeats)
        row["native / SuperSuit"] = row["native agent-steps/s"] / row["SuperSuit agent-steps/s"]
        rows.append(row)
    return rows


def write_benchmarks(path: str | os.PathLike, body: str) -> None:
    """Replace the generated block of BENCHMARKS.md (between the markers) with `body`."""
    path = Path(path)
    text = path.read_text() if path.exists() else f"# Benchmarks\n\n{START_MARK}\n{END_MARK}\n"
    if START_MARK not in text:
        text = text.rstrip() + f"\n\n{START_MARK}\n{END_MARK}\n"
    head, rest = text.split(START_MARK, 1)
    tail = rest.split(END_MARK, 1)[1] if END_MARK in rest else ""
    atomic_write_text(path, f"{head}{START_MARK}\n{body.strip()}\n{END_MARK}{tail}")


def run_suite(out: str | os.PathLike = "BENCHMARKS.md", quick: bool = False) -> str:
    """Run every benchmark, print nothing, and write the generated block of `out`; returns it."""
    repeats = 3 if quick else 5
    batches = (1, 16) if quick else (1, 16, 256, 1024)
    core = [core_step_cost(b, s, repeats) for b in ((1, 16) if quick else (1, 256, 1024)) for s in ("iid", "trace")]
    memory = [core_memory(16 if quick else 1024, s) for s in ("iid", "trace")]
    sections = [
        f"Machine: {machine_description()}",
        f"Medians of {repeats} repeats.",
        "### Core step cost (per batch step; stages timed on their own)", markdown_table(core),
        "### Core memory", markdown_table(memory),
        "### ParallelEnv against mpe2 simple_spread_v3", markdown_table(parallel_env_vs_mpe(repeats)),
        "### Native batched VecEnv against the SuperSuit path (shared layout)",
        markdown_table(vec_envs(batches, repeats)),
    ]
    body = "\n\n".join(sections)
    write_benchmarks(out, body)
    return body
