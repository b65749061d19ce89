"""Benchmarks: medians of repeated timings, printed and written into BENCHMARKS.md.

Each benchmark returns rows (dicts) and a markdown table. `write_benchmarks` replaces the
block between the markers in BENCHMARKS.md and leaves the hand-written notes around it.
Timings are medians over `repeats` repeats, each long enough to swamp timer noise.
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from uav_marl.config import atomic_write_text, make_config
from uav_marl.core import World

BLOCKS = ("suite", "time-to-target")
"""Generated blocks of BENCHMARKS.md, each between its own pair of markers."""
STAGES = ("mobility", "channel", "fading", "metrics", "aoa", "observation")


def _calls_per_repeat(fn: Callable[[], Any], min_seconds: float) -> int:
    fn()
    calls, start = 0, time.perf_counter()
    while calls == 0 or time.perf_counter() - start < min_seconds / 4:
        fn()
        calls += 1
    return max(1, round(min_seconds * calls / (time.perf_counter() - start)))


def _timed(fn: Callable[[], Any], calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls


def seconds_per_call(fn: Callable[[], Any], repeats: int = 5, min_seconds: float = 0.2) -> float:
    """Median over `repeats` of the mean time of one call, each repeat lasting >= min_seconds."""
    calls = _calls_per_repeat(fn, min_seconds)
    return statistics.median(_timed(fn, calls) for _ in range(repeats))


def interleaved_seconds(fns: dict[str, Callable[[], Any]], repeats: int = 5,
                        min_seconds: float = 0.2) -> dict[str, list[float]]:
    """Seconds per call of each candidate, measured in turns within every repeat, so that a
    burst of machine noise hits the candidates alike; returns the per-repeat samples."""
    calls = {name: _calls_per_repeat(fn, min_seconds) for name, fn in fns.items()}
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(_timed(fn, calls[name]))
    return samples


def median_ratio(numerator: list[float], denominator: list[float]) -> float:
    """Median of the per-repeat ratios of two interleaved sample lists."""
    return statistics.median(n / d for n, d in zip(numerator, denominator, strict=True))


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
    samples = interleaved_seconds({name: runner(env) for name, env in envs.items()}, repeats)
    base = samples[next(iter(envs))]
    return [{"env": name, "steps/s": 1.0 / statistics.median(s), "x simple_spread": median_ratio(base, s)}
            for name, s in samples.items()]


def vec_envs(batches: Iterable[int] = (1, 16, 256), repeats: int = 5, sampler: str = "iid") -> list[dict[str, Any]]:
    """Agent-steps/s of the native batched env (shared layout) and the SuperSuit path, same run."""
    from uav_marl.wrappers import BatchedVecEnv, supersuit_vec_env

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


def markers(block: str) -> tuple[str, str]:
    """The start and end markers of a generated block."""
    return f"<!-- bench:{block}:start -->", f"<!-- bench:{block}:end -->"


def write_benchmarks(path: str | os.PathLike, body: str, block: str = "suite") -> None:
    """Replace generated `block` of BENCHMARKS.md (between its markers) with `body`, keeping the rest."""
    path = Path(path)
    start, end = markers(block)
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    if start not in text:
        text = text.rstrip() + f"\n\n{start}\n{end}\n"
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1] if end in rest else "\n"
    atomic_write_text(path, f"{head}{start}\n{body.strip()}\n{end}{tail}")


def run_suite(out: str | os.PathLike = "BENCHMARKS.md", quick: bool = False) -> str:
    """Run every benchmark, print nothing, and write the generated block of `out`; returns it."""
    import torch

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


def _plain_td3_updates(obs_dim: int, act_dim: int, hidden: list[int], batch: int, buffer: dict[str, Any],
                       updates: int, max_grad_norm: float = 1.0, gamma: float = 0.99, tau: float = 0.005,
                       policy_delay: int = 2, noise: float = 0.2, noise_clip: float = 0.5) -> float:
    """Seconds for `updates` hand-written TD3 updates with the same networks, batch and clipping."""
    import torch
    from torch import nn

    def mlp(inputs: int, outputs: int, squash: bool) -> nn.Sequential:
        layers, width = [], inputs
        for units in hidden:
            layers += [nn.Linear(width, units), nn.ReLU()]
            width = units
        layers.append(nn.Linear(width, outputs))
        if squash:
            layers.append(nn.Tanh())
        return nn.Sequential(*layers)

    actor, critics = mlp(obs_dim, act_dim, True), [mlp(obs_dim + act_dim, 1, False) for _ in range(2)]
    actor_target = mlp(obs_dim, act_dim, True)
    critic_targets = [mlp(obs_dim + act_dim, 1, False) for _ in range(2)]
    actor_target.load_state_dict(actor.state_dict())
    for target, critic in zip(critic_targets, critics, strict=True):
        target.load_state_dict(critic.state_dict())
    critic_params = [p for c in critics for p in c.parameters()]
    actor_opt, critic_opt = torch.optim.Adam(actor.parameters(), 3e-4), torch.optim.Adam(critic_params, 3e-4)
    data = {k: torch.as_tensor(v) for k, v in buffer.items()}
    size = len(data["obs"])
    start = time.perf_counter()
    for step in range(updates):
        idx = torch.randint(0, size, (batch,))
        obs, act, rew, nxt, done = (data[k][idx] for k in ("obs", "act", "rew", "next", "done"))
        with torch.no_grad():
            smoothing = (torch.randn_like(act) * noise).clamp(-noise_clip, noise_clip)
            next_act = (actor_target(nxt) + smoothing).clamp(-1, 1)
            next_in = torch.cat([nxt, next_act], 1)
            target_q = rew + gamma * (1 - done) * torch.min(*(t(next_in) for t in critic_targets))
        current = torch.cat([obs, act], 1)
        critic_loss = sum(nn.functional.mse_loss(c(current), target_q) for c in critics)
        critic_opt.zero_grad()
        critic_loss.backward()
        nn.utils.clip_grad_norm_(critic_params, max_grad_norm)
        critic_opt.step()
        if step % policy_delay == 0:
            actor_loss = -critics[0](torch.cat([obs, actor(obs)], 1)).mean()
            actor_opt.zero_grad()
            actor_loss.backward()
            nn.utils.clip_grad_norm_(actor.parameters(), max_grad_norm)
            actor_opt.step()
            with torch.no_grad():
                for net, target in ((actor, actor_target), *zip(critics, critic_targets, strict=True)):
                    params, targets = list(net.parameters()), list(target.parameters())
                    torch._foreach_mul_(targets, 1 - tau)
                    torch._foreach_add_(targets, params, alpha=tau)
    return time.perf_counter() - start


def td3_update_rate(updates: int = 400, repeats: int = 5) -> dict[str, Any]:
    """Gradient updates/s of our TD3 (SB3 + ClippedAdam) against a plain torch loop, same run.

    Both use the paper's 3 x 256 networks, batch 256, clipping at 1.0 and one intra-op thread,
    on a replay buffer filled with transitions of the centralized env.
    """
    import torch

    from uav_marl.train.algorithms import build_model
    from uav_marl.train.config import make_train_config
    from uav_marl.train.envs import make_vec_env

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
        plain.append(_plain_td3_updates(data["obs"].shape[1], data["act"].shape[1], hidden, config.td3.batch_size,
                                        data, updates, config.td3.max_grad_norm))
    ours_rate, plain_rate = updates / statistics.median(ours), updates / statistics.median(plain)
    return {"networks": f"3 x {config.td3.hidden_units}", "batch": config.td3.batch_size,
            "our updates/s": ours_rate, "plain torch updates/s": plain_rate, "ratio": ours_rate / plain_rate}


def training_throughput(episodes: int = 48, combos: Iterable[tuple[str, str]] = (
        ("td3", "centralized"), ("td3", "shared"), ("ppo", "centralized"), ("ppo", "shared"))) -> list[dict[str, Any]]:
    """Transitions/s of short quick-preset runs (no evaluation), measured after the warm-up."""
    import pandas as pd

    from uav_marl.train.config import make_train_config
    from uav_marl.train.runner import train

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo, mode in combos:
            config = make_train_config("quick", run__algo=algo, run__mode=mode, run__episodes=episodes,
                                       run__eval_every_episodes=10**8, run__checkpoint_every_episodes=10**8,
                                       run__progress=False, td3__warmup_steps=2048)
            run_dir = train(config, Path(tmp) / f"{algo}-{mode}")
            # One row per chunk end; the rate runs from the first chunk end after the warm-up.
            frame = pd.read_csv(run_dir / "metrics" / "train.csv").drop_duplicates("env_steps", keep="last")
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


def hover_reference(config: Any, episodes: int) -> dict[str, float]:
    """hover_oracle's mean R_fair on eval-a and eval-b, on the trainer's evaluation episodes."""
    from uav_marl.config import EVAL_SCENARIOS
    from uav_marl.controllers import make_controller
    from uav_marl.evaluation import run_episodes

    oracle = make_controller("hover_oracle", config)
    return {s: float(np.mean([r["r_fair"] for r in run_episodes(oracle, config, s, episodes)[0]]))
            for s in EVAL_SCENARIOS}


def _scenario_means(rows: Any) -> dict[str, float]:
    """Mean R_fair per scenario of one evaluation point's rows (dicts or a DataFrame)."""
    import pandas as pd

    return pd.DataFrame(rows).groupby("scenario")["r_fair"].mean().to_dict()


def time_to_target(config: Any, run_dir: str | os.PathLike, label: str, fraction: float = 0.95,
                   limit_minutes: float = 20.0) -> dict[str, Any]:
    """Wall-clock and environment steps until the evaluation R_fair first reaches `fraction` of
    hover_oracle's on both eval-a and eval-b. Training stops there or at the time limit; a run
    directory that already finished is read, not trained again."""
    import pandas as pd

    from uav_marl.train.checkpoint import read_manifest
    from uav_marl.train.runner import Trainer

    reference = hover_reference(config.env, config.run.eval_episodes)
    target = {s: fraction * value for s, value in reference.items()}

    def reached(means: dict[str, float]) -> bool:
        return all(means.get(s, -np.inf) >= t for s, t in target.items())

    run_dir = Path(run_dir)
    manifest = run_dir / "manifest.json"
    if not (manifest.exists() and read_manifest(manifest).get("finished")):
        Trainer(config, run_dir).train(
            stop=lambda state, rows: reached(_scenario_means(rows)) or state["wall_seconds"] > 60 * limit_minutes)
    evaluations = pd.read_csv(run_dir / "metrics" / "eval.csv")
    points = [(episode, group) for episode, group in evaluations.groupby("episode", sort=True)]
    hit = next(((e, g) for e, g in points if reached(_scenario_means(g))), None)
    episode, group = hit if hit is not None else points[-1]
    means = _scenario_means(group)
    return {"run": label, "settings": run_settings(config),
            "target R_fair (a / b)": f"{target['eval-a']:.1f} / {target['eval-b']:.1f}",
            "reached": "yes" if hit is not None else f"no (limit {limit_minutes:g} min)",
            "wall-clock (min)": float(group["wall_seconds"].iloc[0]) / 60, "env steps": int(group["env_steps"].iloc[0]),
            "episodes": int(episode), "eval R_fair (a / b)": f"{means['eval-a']:.1f} / {means['eval-b']:.1f}",
            "best so far (a / b)": "{:.1f} / {:.1f}".format(
                *(max(_scenario_means(g)[s] for _, g in points if _scenario_means(g)) for s in ("eval-a", "eval-b")))}


def run_settings(config: Any) -> str:
    """The settings of a training run that time-to-target compares, in one line."""
    td3, reward = config.td3, config.env.reward
    default_reward = type(reward)()
    settings = (f"{config.run.num_worlds} worlds, " + (f"{td3.hidden_layers}x{td3.hidden_units}, UTD "
                f"{td3.update_to_data:g}, batch {td3.batch_size}" if config.run.algo == "td3" else
                f"{config.ppo.hidden_layers}x{config.ppo.hidden_units}, n_steps {config.ppo.n_steps}, "
                f"batch {config.ppo.batch_size}") + f", actions {config.env.uavs.action_mapping}, reward {reward.kind}")
    if (reward.slope, reward.midpoint) != (default_reward.slope, default_reward.midpoint):
        settings += f" (slope {reward.slope:g}, midpoint {reward.midpoint:g})"
    if config.run.algo == "td3" and td3.n_step_returns > 1:
        settings += f", {td3.n_step_returns}-step returns"
    if config.run.torch_threads > 1:
        settings += f", {config.run.torch_threads} torch threads"
    return settings


GENTLE_SIGMOID = {"env__reward__slope": 0.1, "env__reward__midpoint": 10.0}
"""A flatter team sigmoid: its slope is felt from R_fair of about -10 (two UAVs far away) upwards."""

TIME_TO_TARGET_RUNS: dict[str, dict[str, Any]] = {
    "TD3 centralized (quick preset)": {"run__algo": "td3"},
    "TD3 centralized, local reward": {"run__algo": "td3", "env__reward__kind": "local"},
    "TD3 centralized, local reward, fast decay": {"run__algo": "td3", "env__reward__kind": "local",
                                                  "td3__exploration_decay_fraction": 0.05},
    "TD3 centralized, gentle sigmoid": {"run__algo": "td3", **GENTLE_SIGMOID},
    "TD3 centralized, disc actions": {"run__algo": "td3", "env__uavs__action_mapping": "disc"},
    "TD3 centralized, disc actions, gentle sigmoid": {"run__algo": "td3", "env__uavs__action_mapping": "disc",
                                                      **GENTLE_SIGMOID},
    "TD3 shared, 2x256, UTD 0.125, gentle sigmoid": {"run__algo": "td3", "run__mode": "shared",
                                                     "td3__hidden_layers": 2, "td3__update_to_data": 0.125,
                                                     **GENTLE_SIGMOID},
    "TD3 centralized, disc actions, gentle sigmoid, alone with 2 threads": {
        "run__algo": "td3", "env__uavs__action_mapping": "disc", **GENTLE_SIGMOID, "run__torch_threads": 2},
    "PPO centralized (quick preset)": {"run__algo": "ppo"},
}
"""The settings measured for time-to-target: the quick preset and the best variants found."""


def _time_to_target_worker(label: str, overrides: dict[str, Any], run_dir: str, limit_minutes: float,
                           preset: str) -> dict:
    from uav_marl.train.config import make_train_config

    config = make_train_config(preset, **{"run__episodes": 20_000, "run__eval_every_episodes": 40,
                                          "run__progress": False, "run__checkpoint_every_episodes": 400,
                                          **overrides})
    return time_to_target(config, run_dir, label, limit_minutes=limit_minutes)


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in label.lower()).strip("-")


def run_time_to_target(out: str | os.PathLike = "BENCHMARKS.md", workdir: str | os.PathLike = "runs/time-to-target",
                       runs: dict[str, dict[str, Any]] | None = None, limit_minutes: float = 20.0,
                       workers: int = 2, preset: str = "quick") -> str:
    """Measure time-to-target for each setting (two at a time, one core each); write the block.

    Runs live in `workdir` under a folder named after their label; finished ones are read
    back instead of trained again, so an interrupted benchmark can be completed.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import torch

    torch.set_num_threads(1)  # as in the workers, so the machine line below says what ran
    runs = TIME_TO_TARGET_RUNS if runs is None else runs
    workdir = Path(workdir)
    # A run with more than one torch thread needs the machine to itself, so it runs after the others.
    from uav_marl.train.config import make_train_config

    single = {label: o for label, o in runs.items() if make_train_config(preset, **o).run.torch_threads == 1}
    alone = {label: o for label, o in runs.items() if label not in single}
    results: dict[str, dict] = {}
    for group, group_workers in ((single, workers), (alone, 1)):
        if not group:
            continue
        with ProcessPoolExecutor(max_workers=group_workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {label: pool.submit(_time_to_target_worker, label, overrides, str(workdir / _slug(label)),
                                          limit_minutes, preset) for label, overrides in group.items()}
            results.update((label, future.result()) for label, future in futures.items())
    rows = [results[label] for label in runs]
    body = "\n\n".join([
        f"Machine: {machine_description()}",
        f"{workers} runs at a time, one core and one torch thread each (a run with more threads alone, "
        "after the others); evaluation every 40 episodes on eval-a "
        "and eval-b (2 episodes each, the fixed evaluation seed); target: 95% of hover_oracle's R_fair on both. "
        f"Paper: TD3 reaches about 22 after about 1e4 episodes (2.56M steps).",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="time-to-target")
    return body
