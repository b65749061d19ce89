"""Benchmarks of the simulator and its faces: core step cost by stage, memory, the ParallelEnv
against mpe2's simple_spread, and the native batched VecEnv against the SuperSuit path."""

from __future__ import annotations

import statistics
import tracemalloc
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from uav_marl.bench.timing import interleaved_seconds, median_ratio, seconds_per_call
from uav_marl.config import make_config
from uav_marl.core import World
from uav_marl.env import parallel_env
from uav_marl.wrappers import BatchedVecEnv, supersuit_vec_env

try:  # a dev dependency (the reference benchmark), so the time-to-target runs need not have it
    from mpe2 import simple_spread_v3
except ImportError:  # pragma: no cover - depends on the installation
    simple_spread_v3 = None


def _stepper(world: World, actions: np.ndarray) -> Callable[[], Any]:
    def step() -> None:
        if world.t >= world.max_steps:
            world.reset()
        world.step(actions)

    return step


def core_step_cost(batch: int, sampler: str = "iid", repeats: int = 5, **overrides: Any) -> dict[str, Any]:
    """Cost of one core step (amortized resets included) and of each stage timed on its own
    (through the core's profiling hook, `World.stage_calls`)."""
    world = World(make_config(channel__fading_sampler=sampler, **overrides), batch_size=batch)
    world.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (batch, world.n_uavs, 2))
    step_s = seconds_per_call(_stepper(world, actions), repeats)
    world.reset(seed=0)
    for _ in range(5):
        world.step(actions)
    row: dict[str, Any] = {"B": batch, "fading sampler": sampler, "step (us)": step_s * 1e6,
                           "agent-steps/s": batch * world.n_uavs / step_s}
    for name, fn in world.stage_calls(actions).items():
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


def _env_stepper(env: Any) -> Callable[[], Any]:
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = {a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.possible_agents}

    def step() -> None:
        if not env.agents:
            env.reset()
        env.step(actions)

    return step


def parallel_env_vs_mpe(repeats: int = 5) -> list[dict[str, Any]]:
    """ParallelEnv steps/s (all radio effects on) against mpe2's simple_spread_v3, same run."""
    if simple_spread_v3 is None:
        raise RuntimeError("the ParallelEnv benchmark compares against mpe2 (a dev dependency): "
                           "pip install 'mpe2>=1.1,<1.2'")
    envs: dict[str, Any] = {
        "mpe2 simple_spread_v3 (3 agents, continuous)": simple_spread_v3.parallel_env(
            continuous_actions=True, max_cycles=256),
        "uav_marl ParallelEnv, iid fading": parallel_env(),
        "uav_marl ParallelEnv, trace fading": parallel_env(channel__fading_sampler="trace"),
    }
    samples = interleaved_seconds({name: _env_stepper(env) for name, env in envs.items()}, repeats)
    base = samples[next(iter(envs))]
    return [{"env": name, "steps/s": 1.0 / statistics.median(s), "x simple_spread": median_ratio(base, s)}
            for name, s in samples.items()]


def vec_envs(batches: Iterable[int] = (1, 16, 256), repeats: int = 5, sampler: str = "iid") -> list[dict[str, Any]]:
    """Agent-steps/s of the native batched env (shared layout) and the SuperSuit path, same run."""
    rows = []
    for batch in batches:
        steppers = {}
        for name, venv in (("native", BatchedVecEnv(num_worlds=batch, layout="shared",
                                                    channel__fading_sampler=sampler)),
                           ("SuperSuit", supersuit_vec_env(num_worlds=batch, channel__fading_sampler=sampler))):
            venv.seed(0)
            venv.reset()
            actions = np.random.default_rng(0).uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
            steppers[name] = lambda v=venv, a=actions: v.step(a)
        samples = interleaved_seconds(steppers, repeats)
        n = batch * make_config().n_uavs
        rows.append({"B": batch, "native agent-steps/s": n / statistics.median(samples["native"]),
                     "SuperSuit agent-steps/s": n / statistics.median(samples["SuperSuit"]),
                     "native / SuperSuit": median_ratio(samples["SuperSuit"], samples["native"])})
    return rows


__all__ = ["core_memory", "core_step_cost", "parallel_env_vs_mpe", "vec_envs"]
