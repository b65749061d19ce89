"""Time-to-target: wall-clock and environment steps until a training run's evaluation R_fair
first reaches a share of hover_oracle's, for the settings in `TIME_TO_TARGET_RUNS`."""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from uav_marl.bench.timing import machine_description
from uav_marl.bench.writer import write_benchmarks
from uav_marl.evaluation_targets import TARGET_FRACTION, first_reaching, hover_targets
from uav_marl.tables import markdown_table
from uav_marl.train.config import TrainConfig, make_train_config
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer

logger = logging.getLogger(__name__)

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


def _scenario_means(rows: Any) -> dict[str, float]:
    """Mean R_fair per scenario of one evaluation point's rows (dicts or a DataFrame)."""
    return pd.DataFrame(rows).groupby("scenario")["r_fair"].mean().to_dict()


def time_to_target(config: TrainConfig, run_dir: str | os.PathLike, label: str, fraction: float = TARGET_FRACTION,
                   limit_minutes: float = 20.0) -> dict[str, Any]:
    """Wall-clock and environment steps until the evaluation R_fair first reaches `fraction` of
    hover_oracle's on both eval-a and eval-b. Training stops there or at the time limit; a run
    directory that already finished is read, not trained again."""
    target = hover_targets(config.env, config.run.eval_episodes, fraction)

    def reached(means: dict[str, float]) -> bool:
        return all(means.get(s, -np.inf) >= t for s, t in target.items())

    run = RunDir(run_dir)
    if run.finished():
        logger.info("time-to-target: %s already finished in %s; reading it", label, run)
    else:
        Trainer(config, run.path).train(
            stop=lambda state, rows: reached(_scenario_means(rows)) or state["wall_seconds"] > 60 * limit_minutes)
    rows = run.eval_metrics()
    curves = rows.groupby(["episode", "scenario"])["r_fair"].mean().unstack()  # evaluation points x scenarios
    hit = first_reaching(curves.index.to_numpy(dtype=float), curves[list(target)].to_numpy(),
                         np.array(list(target.values())))
    episode = int(hit) if np.isfinite(hit) else int(curves.index[-1])
    at, means, best = rows[rows["episode"] == episode].iloc[0], curves.loc[episode], curves.max()
    return {"run": label, "settings": run_settings(config),
            "target R_fair (a / b)": f"{target['eval-a']:.1f} / {target['eval-b']:.1f}",
            "reached": "yes" if np.isfinite(hit) else f"no (limit {limit_minutes:g} min)",
            "wall-clock (min)": float(at["wall_seconds"]) / 60, "env steps": int(at["env_steps"]),
            "episodes": int(episode), "eval R_fair (a / b)": f"{means['eval-a']:.1f} / {means['eval-b']:.1f}",
            "best so far (a / b)": f"{best['eval-a']:.1f} / {best['eval-b']:.1f}"}


def run_settings(config: TrainConfig) -> str:
    """The settings of a training run that time-to-target compares, in one line."""
    algorithm, reward = config.algorithm, config.env.reward
    default_reward = type(reward)()
    settings = (f"{config.run.num_worlds} worlds, {algorithm.run_settings(config)}, "
                f"actions {config.env.uavs.action_mapping}, reward {reward.kind}")
    if (reward.slope, reward.midpoint) != (default_reward.slope, default_reward.midpoint):
        settings += f" (slope {reward.slope:g}, midpoint {reward.midpoint:g})"
    for note in algorithm.setting_notes(config):
        settings += f", {note}"
    if config.run.torch_threads > 1:
        settings += f", {config.run.torch_threads} torch threads"
    return settings


def _run_config(preset: str, overrides: dict[str, Any]) -> TrainConfig:
    """The training config of one time-to-target run: long budget, frequent evaluation."""
    return make_train_config(preset, **{"run__episodes": 20_000, "run__eval_every_episodes": 40,
                                        "run__progress": False, "run__checkpoint_every_episodes": 400, **overrides})


def _time_to_target_worker(label: str, overrides: dict[str, Any], run_dir: str, limit_minutes: float,
                           preset: str) -> dict:
    return time_to_target(_run_config(preset, overrides), run_dir, label, limit_minutes=limit_minutes)


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in label.lower()).strip("-")


def run_time_to_target(out: str | os.PathLike = "BENCHMARKS.md", workdir: str | os.PathLike = "runs/time-to-target",
                       runs: dict[str, dict[str, Any]] | None = None, limit_minutes: float = 20.0,
                       workers: int = 2, preset: str = "quick") -> str:
    """Measure time-to-target for each setting (two at a time, one core each); write the block.

    Runs live in `workdir` under a folder named after their label; finished ones are read
    back instead of trained again, so an interrupted benchmark can be completed.
    """
    torch.set_num_threads(1)  # as in the workers, so the machine line below says what ran
    runs = TIME_TO_TARGET_RUNS if runs is None else runs
    workdir = Path(workdir)
    # A run with more than one torch thread needs the machine to itself, so it runs after the others.
    single = {label: o for label, o in runs.items() if make_train_config(preset, **o).run.torch_threads == 1}
    alone = {label: o for label, o in runs.items() if label not in single}
    results: dict[str, dict] = {}
    for group, group_workers in ((single, workers), (alone, 1)):
        if not group:
            continue
        with ProcessPoolExecutor(max_workers=group_workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {label: pool.submit(_time_to_target_worker, label, overrides, str(workdir / _slug(label)),
                                          limit_minutes, preset) for label, overrides in group.items()}
            for label, future in futures.items():
                results[label] = future.result()
                logger.info("time-to-target: %s: %s", label, results[label]["reached"])
    rows = [results[label] for label in runs]
    body = "\n\n".join([
        f"Machine: {machine_description()}",
        f"{workers} runs at a time, one core and one torch thread each (a run with more threads alone, "
        "after the others); evaluation every 40 episodes on eval-a and eval-b (2 episodes each, the fixed "
        f"evaluation seed); target: {TARGET_FRACTION:.0%} of hover_oracle's R_fair on both. "
        f"Paper: TD3 reaches about 22 after about 1e4 episodes (2.56M steps).",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="time-to-target")
    return body
