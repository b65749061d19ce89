"""A study's data for its report, gathered once.

Every finished trial's final evaluation (run here the first time, then cached in the trial), its
evaluation curve, budget and training tail; the controllers on the same episodes; and the tables
derived from them (aggregates with intervals, comparisons, time to target). The trials are the
ones the engine resolved (`StudyDir.trials`: engine.json's configs), never the spec resolved again.

Every R_fair is given twice: the episode average, and on station (`ON_STATION_RULE`).
"""

from __future__ import annotations

import datetime
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from tqdm import tqdm

from uav_marl.config import EVAL_SCENARIOS, ConfigError, EnvConfig
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.evaluation import EVAL_SEED, SWEEP_SPEEDS, evaluate, wind_sweep
from uav_marl.evaluation_targets import first_reaching
from uav_marl.study import stats
from uav_marl.study.final_eval import FINAL_EPISODES, SWEEP_EPISODES, final_evaluation
from uav_marl.study.spec import StudySpec, Trial
from uav_marl.study.studydir import EngineRecord, StudyDir, trial_done
from uav_marl.train.config import TrainConfig
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import code_revisions

ON_STATION = "r_fair_on_station"
"""The on-station R_fair column (`uav_marl.core.episode.ON_STATION_METRICS`)."""
ARRIVED = "on_station_episodes"
"""Per trial (or controller) and scenario: the episodes in which every UAV came on station."""
METRICS = ("r_fair", ON_STATION)
"""The two R_fair figures of the report: the episode average and on station."""
SCENARIO_GROUPS = (("eval-a", ("eval-a",)), ("eval-b", ("eval-b",)), ("pooled", EVAL_SCENARIOS))
"""The scenario groups the aggregates are given for."""


def on_station_rule(config: EnvConfig) -> str:
    """The on-station rule in words, with this study's radius."""
    return (f"a UAV is on station when its horizontal distance to its hotspot's centre is within the hotspot's "
            f"radius ({config.hotspots.radius:g} m, the UEs' disc); an episode's on-station R_fair is the mean "
            "R_fair from the first step at which every UAV is on station to the episode's end (whether they stay "
            "or not), and a policy's is the mean over the episodes where that step comes (those counted as "
            "`on station`)")


CURVE_COLUMNS = ("arm", "seed", "episode", "env_steps", "wall_seconds", "scenario", "r_fair", "reward")
"""The columns of a study's evaluation curves (`StudyData.curves`, curves.csv)."""


@dataclass
class StudyData:
    """Everything the report reads, gathered once from the trials."""

    spec: StudySpec
    study: StudyDir
    engine: EngineRecord
    trials: list[Trial]
    """Every trial of the study with the config the engine resolved for it."""
    scores: pd.DataFrame
    """One row per finished trial and scenario: the final evaluation's means (`episode_means`)."""
    curves: pd.DataFrame
    sweep: pd.DataFrame
    budgets: pd.DataFrame
    train_tail: pd.DataFrame
    missing: list[str] = field(default_factory=list)
    code: dict[str, str] = field(default_factory=dict)
    """{trial key: the code revisions it ran, "not recorded" for runs older than the record}."""
    in_progress: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=CURVE_COLUMNS))
    """The evaluation points of the trials still training, up to their last checkpoint (`curves`'
    columns); in no aggregate."""

    @property
    def arms(self) -> list[str]:
        return [a for a in self.spec.arms if a in set(self.scores["arm"])]

    @property
    def reused(self) -> dict[str, str]:
        """{trial key: where `--reuse` copied it from (engine.json, `EngineRecord.reused`)}."""
        return dict(self.engine.reused)

    def arm_config(self, arm: str) -> TrainConfig:
        """The config of `arm`'s first trial (its trials differ only in the seed)."""
        return next(t.config for t in self.trials if t.arm == arm)

    def seeds_of(self, arm: str) -> int:
        return int(self.scores.loc[self.scores["arm"] == arm, "seed"].nunique())

    def trained_here(self) -> list[Trial]:
        """The finished trials this study directory trained (not copied in with `--reuse`)."""
        return [t for t in self.trials if t.key not in self.reused and trial_done(self.study.run(t))]

    def wall_clock_minutes(self) -> tuple[float, int]:
        """Minutes from the first of `trained_here`'s creation to the last one's final evaluation
        (nan when there are none), and how many of them end at a lower bound: a final evaluation
        written before info.json recorded `evaluated_at` ends at the trial's creation plus its
        training and evaluation seconds (time stopped between sessions left out)."""
        created, ended, bounded = [], [], 0
        for trial in self.trained_here():
            start = datetime.datetime.fromisoformat(self.study.run(trial).manifest()["created"]).timestamp()
            info = self.study.final_eval(trial).info()
            if "evaluated_at" in info:
                end = datetime.datetime.fromisoformat(info["evaluated_at"]).timestamp()
            else:
                end, bounded = start + info["wall_seconds"] + info.get("evaluation_seconds", 0.0), bounded + 1
            created.append(start)
            ended.append(end)
        return ((max(ended) - min(created)) / 60 if created else math.nan), bounded


def episode_means(frame: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Per group of `by`: the episode count, the mean of every metric over its episodes (the
    on-station metrics over the episodes that came on station) and `ARRIVED`."""
    metrics = [c for c in frame.columns if c not in (*by, "policy", "wind", "scenario", "episode")]
    grouped = frame.groupby(list(by), sort=False)
    means = grouped[metrics].mean()
    means.insert(0, "episodes", grouped.size())
    means[ARRIVED] = grouped[ON_STATION].count()
    return means.reset_index()


def _train_tail(train: pd.DataFrame, fraction: float = 0.1) -> dict[str, float]:
    """Mean and std of the training-episode reward over the last `fraction` of the episodes."""
    tail = train.tail(max(1, math.ceil(fraction * len(train))))
    return {"train_reward": float(tail["reward"].mean()), "train_reward_std": float(tail["reward"].std(ddof=1)),
            "train_r_fair": float(tail["r_fair"].mean())}


def evaluation_points(run: RunDir, up_to: float = math.inf) -> pd.DataFrame:
    """A run's training evaluations, one row per (episode, scenario) with the means over its
    evaluation episodes; `up_to`: only the points at or before that many episodes."""
    rows = run.eval_metrics()
    rows = rows[(rows["episode"] <= up_to) & rows["r_fair"].notna()]
    return rows.groupby(["episode", "scenario"], as_index=False).agg(
        env_steps=("env_steps", "first"), wall_seconds=("wall_seconds", "first"), r_fair=("r_fair", "mean"),
        reward=("reward", "mean"))


def _in_progress_points(run: RunDir) -> pd.DataFrame:
    """A training run's evaluation points as of its last checkpoint (the rows after it may be half
    written, and a resume writes them again); none before its first checkpoint."""
    if not run.is_run() or not run.metrics_csv("eval").is_file():
        return pd.DataFrame(columns=CURVE_COLUMNS)
    return evaluation_points(run, up_to=run.checkpoint_episodes())


def collect(study_dir: str | os.PathLike, episodes: int = FINAL_EPISODES, progress: bool = True) -> StudyData:
    """Final-evaluate every finished trial (cached in the trial) and gather its metrics."""
    study = StudyDir(study_dir).check_study()
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"--episodes: got {episodes!r}; allowed: an integer of at least 1")
    engine = study.read_engine() if study.started() else EngineRecord()
    trials = study.trials(engine, strict=False)
    scores, curves, sweeps, budgets, tails, missing, code, in_progress = [], [], [], [], [], [], {}, []
    for trial in tqdm(trials, desc="final evaluation", unit="trial", disable=not progress):
        run = study.run(trial)
        key = {"arm": trial.arm, "seed": trial.seed}
        if not run.finished():
            missing.append(trial.key)
            points = _in_progress_points(run)
            if len(points):
                in_progress.append(points.assign(**key))
            continue
        info = final_evaluation(run.path, episodes=episodes)
        final = study.final_eval(trial)
        scores.append(episode_means(pd.read_csv(final.episodes_file), ["scenario"]).assign(**key))
        sweep = pd.read_csv(final.sweep_file)
        sweeps.append(sweep.groupby("wind_speed", as_index=False)["r_fair"].mean().assign(**key))
        curves.append(evaluation_points(run).assign(**key))
        budgets.append({**key, "episodes": info["train_episodes"], "env_steps": info["env_steps"],
                        "gradient_steps": info["gradient_steps"], "wall_seconds": info["wall_seconds"]})
        tails.append({**key, **_train_tail(run.train_metrics())})
        code[trial.key] = code_summary(run.manifest())
    if not scores:
        raise ConfigError(f"{study}: no trial has finished yet ({len(missing)} missing); "
                          f"continue it with `uav-marl study resume {study}`")
    score_frame = pd.concat(scores, ignore_index=True)
    score_frame = score_frame[["arm", "seed", *[c for c in score_frame.columns if c not in ("arm", "seed")]]]
    curves_frame = pd.concat(curves, ignore_index=True)[list(CURVE_COLUMNS)]
    in_progress_frame = (pd.concat(in_progress, ignore_index=True)[list(CURVE_COLUMNS)] if in_progress else
                         pd.DataFrame(columns=CURVE_COLUMNS))
    return StudyData(study.spec(), study, engine, trials, score_frame, curves_frame,
                     pd.concat(sweeps, ignore_index=True)[["arm", "seed", "wind_speed", "r_fair"]],
                     pd.DataFrame(budgets).sort_values(["arm", "seed"]), pd.DataFrame(tails), missing, code,
                     in_progress_frame)


def code_summary(manifest: dict) -> str:
    """The code revisions a run ran (`code_revisions`), as one string."""
    revisions = code_revisions(manifest)
    if revisions is None:
        return "not recorded"
    return " then ".join(revision or "unidentified" for revision in revisions)


def code_note(code: dict[str, str]) -> str:
    """One line on the code the trials ran: the one revision, or each trial's when they differ."""
    distinct = sorted(set(code.values()))
    if len(distinct) == 1:
        return f"Code: every trial ran {distinct[0]} (the run manifests' `code_revision`)."
    by_revision = {revision: [t for t, r in code.items() if r == revision] for revision in distinct}
    return (f"**Code: the trials ran {len(distinct)} different code revisions** (the run manifests' "
            "`code_revision`; \"+dirty\" means edited tracked files): "
            + "; ".join(f"{revision}: {', '.join(trials)}" for revision, trials in by_revision.items()) + ".")


# --- the controllers ---------------------------------------------------------------------------


def reference_scores(config: EnvConfig, episodes: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The controllers on the final evaluation's episodes: (per-scenario means as `episode_means`,
    sweep means)."""
    controllers = {name: make_controller(name, config) for name in CONTROLLERS}
    frame = evaluate(controllers, config, EVAL_SCENARIOS, episodes=episodes, seed=EVAL_SEED)
    table = episode_means(frame, ["policy", "scenario"])
    sweep = wind_sweep(controllers, config, SWEEP_SPEEDS, EVAL_SCENARIOS, SWEEP_EPISODES, EVAL_SEED)
    return table, sweep.groupby(["policy", "wind_speed"], as_index=False)["r_fair"].mean()


def pooled_reference(references: pd.DataFrame, policy: str, metric: str) -> float:
    """A controller's `metric` pooled over the evaluation scenarios (the mean of their means; nan
    if any scenario has none, as on-station R_fair where the UAVs never come on station)."""
    values = references.loc[references["policy"] == policy].set_index("scenario")[metric]
    return float(values.loc[list(EVAL_SCENARIOS)].mean(skipna=False))


# --- the numbers --------------------------------------------------------------------------------


def score_matrix(scores: pd.DataFrame, arm: str, scenarios: Sequence[str] = EVAL_SCENARIOS,
                 metric: str = "r_fair") -> np.ndarray:
    """(seeds, scenarios) of one arm's final-evaluation metric; for on-station R_fair, only the
    seeds that came on station in every one of `scenarios`."""
    table = scores[scores["arm"] == arm].pivot(index="seed", columns="scenario", values=metric)
    matrix = table[list(scenarios)].to_numpy(dtype=np.float64)
    return matrix[~np.isnan(matrix).any(axis=1)]


def curve_tensor(curves: pd.DataFrame, arm: str, column: str = "r_fair") -> tuple[np.ndarray, np.ndarray]:
    """(evaluation episodes, array (seeds, scenarios, points)) of one arm's evaluation curves,
    on the evaluation points every seed reached."""
    rows = curves[curves["arm"] == arm]
    table = rows.pivot_table(index=["seed", "scenario"], columns="episode", values=column).dropna(axis=1)
    seeds = sorted(rows["seed"].unique())
    tensor = np.stack([[table.loc[(seed, s)].to_numpy() for s in EVAL_SCENARIOS] for seed in seeds])
    return table.columns.to_numpy(), tensor


def time_to_target(curves: pd.DataFrame, targets: np.ndarray) -> pd.DataFrame:
    """Per trial: the first evaluation point reaching the targets (episodes, env steps, minutes)."""
    rows = []
    for (arm, seed), group in curves.groupby(["arm", "seed"], sort=False):
        table = group.pivot(index="episode", columns="scenario", values="r_fair")[list(EVAL_SCENARIOS)]
        meta = group.groupby("episode")[["env_steps", "wall_seconds"]].first().loc[table.index]
        episode = first_reaching(table.index.to_numpy(dtype=float), table.to_numpy(), targets)
        hit = math.isfinite(episode)
        rows.append({"arm": arm, "seed": seed, "reached": hit, "episodes": episode,
                     "env_steps": float(meta.loc[episode, "env_steps"]) if hit else math.inf,
                     "minutes": float(meta.loc[episode, "wall_seconds"]) / 60 if hit else math.inf})
    return pd.DataFrame(rows)


def aggregate_table(data: StudyData) -> pd.DataFrame:
    """Per metric (`METRICS`), arm and scenario group (eval-a, eval-b, pooled): IQM and mean with
    intervals over the seeds that have the metric (every seed for the episode average; for
    on-station R_fair those on station in every scenario of the group: ``seeds``)."""
    rows = []
    nan = dict.fromkeys(("iqm", "iqm_low", "iqm_high", "mean", "mean_low", "mean_high"), math.nan)
    for metric in METRICS:
        for label, scenarios in SCENARIO_GROUPS:
            matrices = {arm: score_matrix(data.scores, arm, scenarios, metric) for arm in data.arms}
            present = {arm: m for arm, m in matrices.items() if len(m)}
            estimates = stats.aggregate_intervals(present) if present else {}
            rows += [{"metric": metric, "arm": arm, "scenarios": label, "seeds": len(matrices[arm]),
                      **estimates.get(arm, nan)} for arm in data.arms]
    return pd.DataFrame(rows)


def aggregate(aggregates: pd.DataFrame, arm: str, metric: str = "r_fair", scenarios: str = "pooled") -> dict:
    """One row of `aggregate_table` as a dict."""
    rows = aggregates[(aggregates["arm"] == arm) & (aggregates["metric"] == metric)
                      & (aggregates["scenarios"] == scenarios)]
    return rows.iloc[0].to_dict()


def comparisons(data: StudyData) -> pd.DataFrame:
    """Probability of improvement (pooled final R_fair) for every `compare` pair present."""
    rows = []
    for x, y in data.spec.compare:
        if x not in data.arms or y not in data.arms:
            continue
        p, low, high = stats.probability_of_improvement(score_matrix(data.scores, x), score_matrix(data.scores, y))
        outcome = stats.seeded_verdict(min(data.seeds_of(x), data.seeds_of(y)), low, high, 0.5)
        better = {"holds": f"{x} better", "does not hold": f"{y} better", stats.TOO_FEW: stats.TOO_FEW}.get(
            outcome, "no clear difference")
        rows.append({"x": x, "y": y, "p_x_better": p, "low": low, "high": high, "verdict": better})
    return pd.DataFrame(rows)
