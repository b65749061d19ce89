"""Evaluation: roll policies out on the paper's scenarios, summarise with bootstrap intervals,
and sweep the mean wind speed.

Episodes of one (policy, wind, scenario) run in lockstep as one batch of worlds seeded by the
evaluation seed, so every policy meets exactly the same episodes.

An evaluation cannot mislabel: every policy has one label (a mapping key; no '/' in it), and a
scenario, wind or speed given twice is an error. `run_evaluation` writes everything into an
evaluation folder (`uav_marl.evaluation_dir`: its layout, and how a re-evaluation replaces it).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import scipy.stats
from tqdm import tqdm

from uav_marl.config import (
    EVAL_SCENARIOS,
    SCENARIOS,
    WIND_PRESETS,
    ConfigError,
    EnvConfig,
    config_to_dict,
    is_integer,
    make_config,
    scenario_config,
)
from uav_marl.core import World, team_reward
from uav_marl.core.episode import DETAILED_METRICS, EpisodeMetrics
from uav_marl.evaluation_dir import SUMMARY_METRICS, EvaluationDir, Trajectory, save_evaluation
from uav_marl.policy import Policy

EVAL_SEED = 20_240_601
"""Seed of the evaluation episodes: fixed, so that every policy meets the same episodes."""


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """`value` if it is an integer >= `minimum`, else a one-line ConfigError naming `name`."""
    if not is_integer(value) or value < minimum:
        raise ConfigError(f"{name}: got {value!r}; allowed: an integer >= {minimum}")
    return int(value)


def check_distinct(name: str, values: Sequence[Any], allowed: Sequence[Any] | None = None) -> tuple[Any, ...]:
    """`values` as a tuple if none repeats (and all are `allowed`), else a one-line ConfigError."""
    values = tuple(values)
    if not values:
        raise ConfigError(f"{name}: got none; give at least one")
    for value in values:
        if allowed is not None and value not in allowed:
            raise ConfigError(f"{name}: got {value!r}; allowed: {', '.join(map(str, allowed))}")
    repeated = sorted({str(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ConfigError(f"{name}: {', '.join(repeated)} given more than once; list each once")
    return values


def check_labels(labels: Sequence[str]) -> None:
    """Policy labels: non-empty strings without '/' (they key the trajectory file)."""
    for label in labels:
        if not isinstance(label, str) or not label.strip() or "/" in label or label != label.strip():
            raise ConfigError(f"policy label {label!r}: allowed: a non-empty name without '/' or surrounding spaces")


def run_episodes(policy: Policy, config: EnvConfig, scenario: str, episodes: int = 1, seed: int = EVAL_SEED,
                 record: bool = False) -> tuple[list[dict[str, Any]], list[Trajectory]]:
    """Run `episodes` episodes of `scenario` with `policy` (one batch of worlds, in lockstep).

    Returns:
        one dict per episode with the episode means of every reported metric, and, when
        `record`, one `Trajectory` per episode.
    """
    cfg = scenario_config(config, scenario)
    world = World(cfg, batch_size=check_count("episodes", episodes))
    step = world.reset(seed=seed)
    policy.reset(world)
    metrics = EpisodeMetrics(cfg.metrics, detailed=True, station_radius=cfg.hotspots.radius)
    steps, actions = [step], []
    while not step.truncated:
        action = policy.act(step)
        step = world.step(action)
        metrics.add(step)
        if record:
            steps.append(step)
            actions.append(action)
    means = metrics.means()
    rows = [{"scenario": scenario, "episode": k, **{name: float(v[k]) for name, v in means.items()}}
            for k in range(episodes)]
    trajectories = [_trajectory(steps, actions, k, world.encoder.spread_index) for k in range(episodes)] \
        if record else []
    return rows, trajectories


def _trajectory(steps: list, actions: list, k: int, spread_index: int) -> Trajectory:
    def stack(name: str) -> np.ndarray:
        return np.stack([getattr(s, name)[k] for s in steps])

    return Trajectory(
        uav_position=stack("uav_position"), hotspot_centre=stack("hotspot_centre"), ue_position=stack("ue_position"),
        wind=stack("wind"), drift=stack("drift"), actions=np.stack([a[k] for a in actions]),
        ue_sinr_db=stack("ue_sinr_db"), ue_rate_mbps=stack("ue_rate_mbps"),
        aoa_spread=np.stack([s.observation[k, :, spread_index] for s in steps]),
        r_fair=stack("r_fair"), reward=np.stack([team_reward(s.reward[k]) for s in steps[1:]]),
        move=stack("move"),
    )


def evaluate(policies: Mapping[str, Policy], config: EnvConfig, scenarios: Sequence[str] = ("eval-a", "eval-b"),
             winds: Sequence[str] = ("paper",), episodes: int = 5, seed: int = EVAL_SEED) -> pd.DataFrame:
    """Per-episode metrics of every policy on every (wind preset, scenario)."""
    check_labels(list(policies))
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    winds = check_distinct("winds", winds, list(WIND_PRESETS))
    check_count("episodes", episodes)
    rows = []
    for wind in winds:
        cfg = make_config(config, wind=wind)
        for name, policy in policies.items():
            for scenario in scenarios:
                episode_rows, _ = run_episodes(policy, cfg, scenario, episodes, seed)
                rows += [{"policy": name, "wind": wind, **row} for row in episode_rows]
    return pd.DataFrame(rows)


def bootstrap_interval(values: np.ndarray, confidence: float = 0.95, resamples: int = 2000,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of `values` (scipy.stats.bootstrap).

    A single value, or values that are all equal, give the degenerate interval (v, v).
    """
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2 or np.all(values == values[0]):
        return float(values.mean()), float(values.mean())
    result = scipy.stats.bootstrap((values,), np.mean, confidence_level=confidence, n_resamples=resamples,
                                   method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def summarize(episodes: pd.DataFrame, metrics: Sequence[str] = SUMMARY_METRICS,
              by: Sequence[str] = ("policy", "wind", "scenario")) -> pd.DataFrame:
    """Mean and 95% bootstrap interval of each metric per group."""
    rows = []
    for keys, group in episodes.groupby(list(by), sort=False):
        row: dict[str, Any] = dict(zip(by, keys, strict=True))
        row["episodes"] = len(group)
        for metric in metrics:
            low, high = bootstrap_interval(group[metric].to_numpy())
            row[metric], row[f"{metric}_low"], row[f"{metric}_high"] = float(group[metric].mean()), low, high
        rows.append(row)
    return pd.DataFrame(rows)


SWEEP_SPEEDS = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
"""Mean wind speeds (m/s) of the wind-speed sweep: `evaluate --sweep`, the demo and a study's final evaluation."""
SWEEP_APART = ("static",)
"""Policies the wind-resilience figures keep off the shared axis: static never moves and sits about 50
below the rest, which on one axis flattens every other policy onto the zero line."""


def wind_sweep(policies: Mapping[str, Policy], config: EnvConfig,
               speeds: Sequence[float] = SWEEP_SPEEDS,
               scenarios: Sequence[str] = ("eval-a", "eval-b"), episodes: int = 3,
               seed: int = EVAL_SEED) -> pd.DataFrame:
    """R_fair (and the other metrics) against the mean wind speed (``wind.constant_speed``) under
    the 'paper' wind preset: its components on (``WIND_PRESETS["paper"]``: constant, shear, gust and
    turbulence), any other registered component off."""
    check_labels(list(policies))
    speeds = check_distinct("sweep speeds", [float(s) for s in speeds])
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    check_count("sweep episodes", episodes)
    rows = []
    for speed in speeds:
        cfg = make_config(config, wind="paper", wind__constant_speed=float(speed))
        for name, policy in policies.items():
            for scenario in scenarios:
                episode_rows, _ = run_episodes(policy, cfg, scenario, episodes, seed)
                rows += [{"policy": name, "wind_speed": float(speed), **row} for row in episode_rows]
    return pd.DataFrame(rows)


def check_compatible(configs: Sequence[EnvConfig]) -> None:
    """Raise unless policies trained on `configs` observe and act in the same way (same
    observation layout, hotspots, and UAVs, whose section holds the action mapping and r_max)."""
    for other in configs[1:]:
        for field in ("observation", "hotspots", "uavs"):
            if getattr(other, field) != getattr(configs[0], field):
                raise ConfigError(f"the runs disagree on env.{field}; evaluate them separately")


def run_evaluation(policies: Mapping[str, Policy], config: EnvConfig, algorithms: Mapping[str, str],
                   out: str | os.PathLike, scenarios: Sequence[str] = ("eval-a", "eval-b", "random"),
                   winds: Sequence[str] = ("paper",), episodes: int = 10, seed: int | None = None,
                   sweep_speeds: Sequence[float] = (), sweep_episodes: int = 3,
                   targets: Sequence[str] = (), progress: bool = True) -> Path:
    """Evaluate, summarise, sweep and record trajectories; write everything into `out`.

    Policies are keyed by their labels; a policy with a ``source`` (a trained policy loaded from
    a run) is recorded with it in evaluation.json, so a report can check which runs it covers.
    """
    check_labels(list(policies))
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    winds = check_distinct("winds", winds, list(WIND_PRESETS))
    check_count("episodes", episodes)
    if sweep_speeds:
        check_distinct("sweep speeds", [float(s) for s in sweep_speeds])
        check_count("sweep episodes", sweep_episodes)
    if seed is not None:
        check_count("seed", seed, minimum=0)
    folder = EvaluationDir(out)
    folder.check_new()
    seed = EVAL_SEED if seed is None else seed
    units = len(policies) * (1 + bool(sweep_speeds))
    with tqdm(total=units, desc="evaluate", unit="policy", disable=not progress) as bar:
        frames, sweeps, trajectories = [], [], {s: {} for s in EVAL_SCENARIOS}
        for name, policy in policies.items():
            frames.append(evaluate({name: policy}, config, scenarios, winds, episodes, seed))
            for scenario in EVAL_SCENARIOS:
                _, recorded = run_episodes(policy, config, scenario, 1, seed, record=True)
                trajectories[scenario][name] = recorded[0]
            bar.update()
            if sweep_speeds:
                sweeps.append(wind_sweep({name: policy}, config, sweep_speeds, EVAL_SCENARIOS,
                                         sweep_episodes, seed))
                bar.update()
    episodes_frame = pd.concat(frames, ignore_index=True)
    summary = summarize(episodes_frame)
    overall = summarize(episodes_frame[episodes_frame["scenario"].isin(EVAL_SCENARIOS)],
                        by=("policy", "wind"))
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else None
    runs = {label: dict(policy.source) for label, policy in policies.items() if getattr(policy, "source", None)}
    return save_evaluation(folder.path, episodes_frame, summary, sweep, {
        "targets": list(targets) or list(policies), "labels": list(policies), "runs": runs,
        "algorithms": dict(algorithms), "scenarios": list(scenarios),
        "winds": list(winds), "episodes": episodes, "seed": seed, "sweep_speeds": list(sweep_speeds),
        "sweep_episodes": sweep_episodes, "env": config_to_dict(config)}, overall, trajectories)


__all__ = [
    "DETAILED_METRICS",
    "EVAL_SEED",
    "bootstrap_interval",
    "check_compatible",
    "check_count",
    "check_distinct",
    "check_labels",
    "evaluate",
    "run_episodes",
    "run_evaluation",
    "summarize",
    "wind_sweep",
]
