"""`uav-marl study report`: a study's answer, with intervals, in ``DIR/report/``.

Writes ``scores.csv`` (one row per trial and evaluation scenario: the final evaluation),
``curves.csv`` (every trial's evaluation points), ``sweep.csv`` (final models and the
controllers against the mean wind speed), ``budgets.csv``, ``time_to_target.csv``,
``claims.csv``, the PNG figures and ``report.md``. Unfinished trials are listed as missing and
left out of every aggregate.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from tqdm import tqdm

from uav_marl.config import EVAL_SCENARIOS, ConfigError, EnvConfig, atomic_write_text, config_to_dict
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.evaluation import EVAL_SEED, SWEEP_SPEEDS, evaluate, wind_sweep, write_frame
from uav_marl.evaluation_targets import TARGET_FRACTION, first_reaching, hover_reference
from uav_marl.provenance import cpu_model
from uav_marl.render import colour
from uav_marl.report import save_figure
from uav_marl.study import stats
from uav_marl.study.final_eval import (
    FINAL_EPISODES,
    SWEEP_EPISODES,
    episodes_file,
    final_evaluation,
    info_file,
    sweep_file,
)
from uav_marl.study.spec import StudySpec, read_spec_file, spec_from_dict
from uav_marl.tables import markdown_table
from uav_marl.train.config import make_train_config
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import code_revisions

PAPER = {"td3_r_fair": 22.0, "ppo_r_fair": 16.0, "band": 1.0}
"""The paper's evaluation R_fair (Fig. 2 d: TD3 about 22, PPO about 16) and the tolerance (+-)
within which our interval must lie for "near" to hold."""
FIGURE_SIZE = (8.0, 5.0)
MIN_SEEDS = 3
"""Fewest seeds per arm for a verdict; with fewer, bootstrap intervals are degenerate."""
TOO_FEW = f"inconclusive (fewer than {MIN_SEEDS} seeds)"


@dataclass
class StudyData:
    """Everything the report reads, gathered once from the trials."""

    spec: StudySpec
    study_dir: Path
    scores: pd.DataFrame
    curves: pd.DataFrame
    sweep: pd.DataFrame
    budgets: pd.DataFrame
    train_tail: pd.DataFrame
    missing: list[str] = field(default_factory=list)
    reused: dict[str, str] = field(default_factory=dict)
    """{trial key: source run directory} of the trials `--reuse` copied in (engine.json)."""
    code: dict[str, str] = field(default_factory=dict)
    """{trial key: the code revisions it ran, "not recorded" for runs older than the record}."""

    @property
    def arms(self) -> list[str]:
        return [a for a in self.spec.arms if a in set(self.scores["arm"])]


def _train_tail(train: pd.DataFrame, fraction: float = 0.1) -> dict[str, float]:
    """Mean and std of the training-episode reward over the last `fraction` of the episodes."""
    tail = train.tail(max(1, math.ceil(fraction * len(train))))
    return {"train_reward": float(tail["reward"].mean()), "train_reward_std": float(tail["reward"].std(ddof=1)),
            "train_r_fair": float(tail["r_fair"].mean())}


def collect(study_dir: str | os.PathLike, episodes: int = FINAL_EPISODES, progress: bool = True) -> StudyData:
    """Final-evaluate every finished trial (cached in the trial) and gather its metrics."""
    study_dir = Path(study_dir)
    if not (study_dir / "study.yaml").is_file():
        raise ConfigError(f"{study_dir}: not a study directory (no study.yaml); `uav-marl study run` makes one")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"--episodes: got {episodes!r}; allowed: an integer of at least 1")
    spec = spec_from_dict(read_spec_file(study_dir / "study.yaml"), source=str(study_dir / "study.yaml"))
    scores, curves, sweeps, budgets, tails, missing, code = [], [], [], [], [], [], {}
    for trial in tqdm(spec.trials(), desc="final evaluation", unit="trial", disable=not progress):
        run = RunDir(trial.run_dir(study_dir))
        if not run.finished():
            missing.append(trial.key)
            continue
        info = final_evaluation(run.path, episodes=episodes)
        key = {"arm": trial.arm, "seed": trial.seed}
        final = pd.read_csv(episodes_file(run))
        for scenario, group in final.groupby("scenario", sort=False):
            numeric = group.drop(columns=["scenario", "wind", "episode"], errors="ignore")
            scores.append({**key, "scenario": scenario, "episodes": len(group), **numeric.mean().to_dict()})
        sweep = pd.read_csv(sweep_file(run))
        sweeps.append(sweep.groupby("wind_speed", as_index=False)["r_fair"].mean().assign(**key))
        points = run.eval_metrics().groupby(["episode", "scenario"], as_index=False).agg(
            env_steps=("env_steps", "first"), wall_seconds=("wall_seconds", "first"), r_fair=("r_fair", "mean"),
            reward=("reward", "mean"))
        curves.append(points.assign(**key))
        budgets.append({**key, "episodes": info["train_episodes"], "env_steps": info["env_steps"],
                        "gradient_steps": info["gradient_steps"], "wall_seconds": info["wall_seconds"]})
        tails.append({**key, **_train_tail(run.train_metrics())})
        code[trial.key] = code_summary(run.manifest())
    if not scores:
        raise ConfigError(f"{study_dir}: no trial has finished yet ({len(missing)} missing); "
                           f"continue it with `uav-marl study resume {study_dir}`")
    order = ["arm", "seed"]
    curves_frame = pd.concat(curves, ignore_index=True)[
        ["arm", "seed", "episode", "env_steps", "wall_seconds", "scenario", "r_fair", "reward"]]
    return StudyData(spec, study_dir, pd.DataFrame(scores), curves_frame,
                     pd.concat(sweeps, ignore_index=True)[["arm", "seed", "wind_speed", "r_fair"]],
                     pd.DataFrame(budgets).sort_values(order), pd.DataFrame(tails), missing, reused_trials(study_dir),
                     code)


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


# --- references --------------------------------------------------------------------------------


def reference_scores(config: EnvConfig, episodes: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The controllers on the final evaluation's episodes: (per-scenario means, sweep means)."""
    controllers = {name: make_controller(name, config) for name in CONTROLLERS}
    frame = evaluate(controllers, config, EVAL_SCENARIOS, episodes=episodes, seed=EVAL_SEED)
    table = frame.groupby(["policy", "scenario"], as_index=False, sort=False)[["r_fair", "reward"]].mean()
    sweep = wind_sweep(controllers, config, SWEEP_SPEEDS, EVAL_SCENARIOS, SWEEP_EPISODES, EVAL_SEED)
    return table, sweep.groupby(["policy", "wind_speed"], as_index=False)["r_fair"].mean()


def hover_targets(config: EnvConfig, episodes: int) -> np.ndarray:
    """Time-to-target's R_fair targets (eval-a, eval-b): a share of hover_oracle's on the
    trainer's evaluation episodes."""
    reference = hover_reference(config, episodes)
    return np.array([TARGET_FRACTION * reference[s] for s in EVAL_SCENARIOS])


# --- the numbers --------------------------------------------------------------------------------


def score_matrix(scores: pd.DataFrame, arm: str, scenarios: Sequence[str] = EVAL_SCENARIOS,
                 metric: str = "r_fair") -> np.ndarray:
    """(seeds, scenarios) of one arm's final-evaluation metric."""
    table = scores[scores["arm"] == arm].pivot(index="seed", columns="scenario", values=metric)
    return table[list(scenarios)].to_numpy(dtype=np.float64)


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


def _fmt(value: float, low: float | None = None, high: float | None = None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    text = f"{value:.{digits}g}"
    return text if low is None else f"{text} [{low:.{digits}g}, {high:.{digits}g}]"


def _reached(rows: pd.DataFrame) -> str:
    return f"{int(rows['reached'].sum())}/{len(rows)}"


def _iqm(values: Mapping[str, float]) -> str:
    return _fmt(values["iqm"], values["iqm_low"], values["iqm_high"])


def aggregate_table(data: StudyData) -> pd.DataFrame:
    """Per arm and scenario group (eval-a, eval-b, pooled): IQM and mean of R_fair with intervals."""
    rows = []
    for label, scenarios in (("eval-a", ("eval-a",)), ("eval-b", ("eval-b",)), ("pooled", EVAL_SCENARIOS)):
        estimates = stats.aggregate_intervals({arm: score_matrix(data.scores, arm, scenarios) for arm in data.arms})
        for arm, values in estimates.items():
            rows.append({"arm": arm, "scenarios": label, "seeds": int((data.scores["arm"] == arm).sum()
                                                                      // len(EVAL_SCENARIOS)), **values})
    return pd.DataFrame(rows)


def seeds_of(data: StudyData, arm: str) -> int:
    return int(data.scores.loc[data.scores["arm"] == arm, "seed"].nunique())


def judge(data: StudyData, arms: tuple[str, ...], low: float, high: float, threshold: float,
          higher_holds: bool = True) -> str:
    """`stats.verdict`, or inconclusive while any of `arms` has fewer than MIN_SEEDS seeds."""
    if min(seeds_of(data, arm) for arm in arms) < MIN_SEEDS:
        return TOO_FEW
    return stats.verdict(low, high, threshold, higher_holds)


def comparisons(data: StudyData) -> pd.DataFrame:
    """Probability of improvement (pooled final R_fair) for every `compare` pair present."""
    rows = []
    for x, y in data.spec.compare:
        if x not in data.arms or y not in data.arms:
            continue
        p, low, high = stats.probability_of_improvement(score_matrix(data.scores, x), score_matrix(data.scores, y))
        outcome = judge(data, (x, y), low, high, 0.5)
        better = {"holds": f"{x} better", "does not hold": f"{y} better", TOO_FEW: TOO_FEW}.get(
            outcome, "no clear difference")
        rows.append({"x": x, "y": y, "p_x_better": p, "low": low, "high": high, "verdict": better})
    return pd.DataFrame(rows)


def arm_of(data: StudyData, algo: str, mode: str) -> str | None:
    """The one arm training `algo` in `mode` (None if there is none, or several)."""
    found = [arm for arm in data.arms if (lambda run: (run.algo, run.mode))(
        data.spec.arm_config(arm, data.spec.seeds[0]).run) == (algo, mode)]
    return found[0] if len(found) == 1 else None


def _pair(data: StudyData, algo_x: str, algo_y: str, mode: str) -> tuple[str, str] | None:
    x, y = arm_of(data, algo_x, mode), arm_of(data, algo_y, mode)
    return (x, y) if x and y else None


def near_verdict(values: Mapping[str, float], target: float, band: float = PAPER["band"]) -> str:
    """'holds' if the IQM interval lies within target +- band, 'does not hold' if it misses the
    band entirely, else inconclusive."""
    if values["iqm_high"] < target - band or values["iqm_low"] > target + band:
        return "does not hold"
    inside = values["iqm_low"] >= target - band and values["iqm_high"] <= target + band
    return "holds" if inside else "inconclusive at this budget"


def paper_claims(data: StudyData, ttt: pd.DataFrame) -> pd.DataFrame:
    """Each claim of the paper's Sec. V with our measurement, its interval and a verdict, per
    mode (the paper's setting is centralized), plus centralized vs shared per algorithm."""
    rows = []
    tails = data.train_tail.set_index(["arm", "seed"])

    def tail_matrix(arm: str, column: str, sign: float = 1.0) -> np.ndarray:
        return sign * tails.loc[arm][column].to_numpy(dtype=np.float64)[:, None]

    for mode in ("centralized", "shared"):
        pair = _pair(data, "td3", "ppo", mode)
        if pair is None:
            continue
        td3, ppo = pair
        p, lo, hi = stats.probability_of_improvement(tail_matrix(td3, "train_reward"), tail_matrix(ppo, "train_reward"))
        q, qlo, qhi = stats.probability_of_improvement(tail_matrix(td3, "train_reward_std", -1),
                                                       tail_matrix(ppo, "train_reward_std", -1))
        v1, v2 = judge(data, pair, lo, hi, 0.5), judge(data, pair, qlo, qhi, 0.5)
        rows.append({"mode": mode, "claim": "TD3 trains to a higher, steadier reward (about 0.65)",
                     "measurement": f"P(TD3 higher training reward, last 10% of episodes) = {_fmt(p, lo, hi, 2)}; "
                                    f"P(TD3 steadier: lower std there) = {_fmt(q, qlo, qhi, 2)}; TD3 reward "
                                    f"{tails.loc[td3]['train_reward'].mean():.3f}, PPO "
                                    f"{tails.loc[ppo]['train_reward'].mean():.3f}",
                     "verdict": v1 if v1 == v2 else ("does not hold" if "does not hold" in (v1, v2)
                                                     else "inconclusive at this budget")})
        too_few = min(seeds_of(data, arm) for arm in pair) < MIN_SEEDS
        est = stats.aggregate_intervals({td3: score_matrix(data.scores, td3), ppo: score_matrix(data.scores, ppo)})
        band = PAPER["band"]
        verdicts = [near_verdict(est[td3], PAPER["td3_r_fair"]), near_verdict(est[ppo], PAPER["ppo_r_fair"])]
        combined = TOO_FEW if too_few else "does not hold" if "does not hold" in verdicts else (
            "holds" if verdicts == ["holds", "holds"] else "inconclusive at this budget")
        rows.append({"mode": mode, "claim": "TD3 evaluates near 22 and PPO near 16 (R_fair)",
                     "measurement": f"IQM R_fair TD3 {_iqm(est[td3])} ({verdicts[0]}), PPO {_iqm(est[ppo])} "
                                    f"({verdicts[1]}); 'near' = interval within +-{band:g}",
                     "verdict": combined})
        t = ttt.set_index(["arm", "seed"])
        faster_x = -t.loc[td3]["episodes"].to_numpy(dtype=np.float64)[:, None]
        faster_y = -t.loc[ppo]["episodes"].to_numpy(dtype=np.float64)[:, None]
        p, lo, hi = stats.probability_of_improvement(faster_x, faster_y)
        rows.append({"mode": mode, "claim": "TD3 converges faster",
                     "measurement": f"P(TD3 reaches {TARGET_FRACTION:.0%} of hover_oracle in fewer episodes) = "
                                    f"{_fmt(p, lo, hi, 2)}; reached: TD3 {_reached(t.loc[td3])}, PPO "
                                    f"{_reached(t.loc[ppo])} seeds",
                     "verdict": judge(data, pair, lo, hi, 0.5)})
        r, lo, hi = stats.std_ratio(score_matrix(data.scores, td3), score_matrix(data.scores, ppo))
        rows.append({"mode": mode, "claim": "TD3 varies less across initializations (seeds)",
                     "measurement": f"std over seeds of final R_fair, TD3 / PPO = {_fmt(r, lo, hi, 2)}",
                     "verdict": judge(data, pair, lo, hi, 1.0, higher_holds=False)})
    for algo in ("td3", "ppo"):
        x, y = arm_of(data, algo, "centralized"), arm_of(data, algo, "shared")
        if x and y:
            p, lo, hi = stats.probability_of_improvement(score_matrix(data.scores, x), score_matrix(data.scores, y))
            outcome = {"holds": "centralized better", "does not hold": "shared better", TOO_FEW: TOO_FEW}.get(
                judge(data, (x, y), lo, hi, 0.5), "no clear difference (inconclusive)")
            rows.append({"mode": "ours", "claim": f"{algo.upper()}: centralized vs parameter-shared",
                         "measurement": f"P(centralized > shared, pooled final R_fair) = {_fmt(p, lo, hi, 2)}",
                         "verdict": outcome})
    return pd.DataFrame(rows, columns=["mode", "claim", "measurement", "verdict"])


# --- figures -------------------------------------------------------------------------------------


def _arm_colours(arms: Sequence[str]) -> dict[str, str]:
    return {arm: colour(k) for k, arm in enumerate(arms)}


def final_scores_figure(aggregates: pd.DataFrame, references: pd.DataFrame) -> Figure:
    """IQM of final R_fair with 95% intervals per arm, for eval-a, eval-b and pooled."""
    groups = list(dict.fromkeys(aggregates["scenarios"]))
    figure = Figure(figsize=(9.0, 3.2))
    axes = figure.subplots(1, len(groups), sharex=True)
    for ax, group in zip(np.atleast_1d(axes), groups, strict=True):
        rows = aggregates[aggregates["scenarios"] == group]
        y = np.arange(len(rows))
        ax.errorbar(rows["iqm"], y, xerr=[rows["iqm"] - rows["iqm_low"], rows["iqm_high"] - rows["iqm"]], fmt="o",
                    capsize=3)
        hover = references[references["policy"] == "hover_oracle"]
        value = hover["r_fair"].mean() if group == "pooled" else hover.loc[hover["scenario"] == group, "r_fair"].mean()
        ax.axvline(value, color="grey", ls="--", lw=1, label="hover_oracle")
        ax.set_yticks(y, rows["arm"], fontsize=8)
        ax.set_title(group, fontsize=9)
        ax.set_xlabel("final R_fair (IQM, 95% CI)", fontsize=8)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    figure.tight_layout()
    return figure


def sample_efficiency_figure(data: StudyData) -> Figure:
    """IQM of evaluation R_fair (eval-a and eval-b) with 95% intervals against environment
    episodes and against wall-clock (the median over seeds at each evaluation point)."""
    colours = _arm_colours(data.arms)
    figure = Figure(figsize=(10.0, 4.0))
    by_steps, by_wall = figure.subplots(1, 2, sharey=True)
    for arm in data.arms:
        episodes, tensor = curve_tensor(data.curves, arm)
        band = stats.iqm_curves({arm: tensor})[arm]
        wall = data.curves[data.curves["arm"] == arm].groupby("episode")["wall_seconds"].median().loc[episodes] / 60
        for ax, x in ((by_steps, episodes), (by_wall, wall.to_numpy())):
            ax.plot(x, band[0], color=colours[arm], label=arm)
            ax.fill_between(x, band[1], band[2], color=colours[arm], alpha=0.2)
    by_steps.set_xlabel("training episodes")
    by_wall.set_xlabel("wall-clock (min, median over seeds)")
    by_steps.set_ylabel("evaluation R_fair (IQM, 95% CI)")
    by_steps.legend(fontsize=8)
    figure.tight_layout()
    return figure


def per_seed_figure(data: StudyData) -> Figure:
    """Every seed's evaluation curve (mean of eval-a and eval-b), one panel per arm."""
    arms = data.arms
    figure = Figure(figsize=(4.0 * len(arms), 3.2))
    axes = np.atleast_1d(figure.subplots(1, len(arms), sharey=True))
    for ax, arm in zip(axes, arms, strict=True):
        rows = data.curves[data.curves["arm"] == arm].groupby(["seed", "episode"], as_index=False)["r_fair"].mean()
        for k, (seed, group) in enumerate(rows.groupby("seed")):
            ax.plot(group["episode"], group["r_fair"], color=colour(k), lw=1, label=f"seed {seed}")
        ax.set_title(arm, fontsize=9)
        ax.set_xlabel("training episodes")
    axes[0].set_ylabel("evaluation R_fair")
    axes[0].legend(fontsize=7)
    figure.tight_layout()
    return figure


def relative_sweep(data: StudyData, reference_sweep: pd.DataFrame) -> pd.DataFrame:
    """Each trial's sweep R_fair minus hover_oracle's at the same wind speed."""
    hover = reference_sweep[reference_sweep["policy"] == "hover_oracle"].set_index("wind_speed")["r_fair"]
    return data.sweep.assign(relative=data.sweep["r_fair"] - data.sweep["wind_speed"].map(hover))


def wind_resilience_figure(data: StudyData, reference_sweep: pd.DataFrame) -> Figure:
    """R_fair relative to hover_oracle against the mean wind speed: mean over seeds and its 95%
    interval per arm, the controllers as dashed lines (static, far below, is left out)."""
    colours = _arm_colours(data.arms)
    relative = relative_sweep(data, reference_sweep)
    hover = reference_sweep[reference_sweep["policy"] == "hover_oracle"].set_index("wind_speed")["r_fair"]
    figure = Figure(figsize=FIGURE_SIZE)
    ax = figure.subplots()
    for arm in data.arms:
        table = relative[relative["arm"] == arm].pivot(index="seed", columns="wind_speed", values="relative")
        speeds = table.columns.to_numpy()
        band = stats.mean_curves({arm: table.to_numpy()[:, None, :]})[arm]
        ax.plot(speeds, band[0], "o-", color=colours[arm], label=arm)
        ax.fill_between(speeds, band[1], band[2], color=colours[arm], alpha=0.2)
    styles = iter(["--", ":", "-."])
    for name, group in reference_sweep.groupby("policy"):
        if name == "static":  # tens below the rest: it would squeeze every other line into one band
            continue
        values = group.set_index("wind_speed")["r_fair"] - hover
        ax.plot(values.index, values.to_numpy(), ls=next(styles, "--"), lw=1.2, color="black", label=name)
    ax.set_xlabel("mean wind speed (m/s)")
    ax.set_ylabel("R_fair minus hover_oracle's")
    ax.legend(fontsize=8)
    figure.tight_layout()
    return figure


def performance_profile_figure(data: StudyData, reference_sweep: pd.DataFrame) -> tuple[Figure, pd.DataFrame]:
    """Score distributions over the wind levels: the fraction of (seed, wind speed) scores whose
    R_fair, normalised by hover_oracle's at that speed, exceeds tau."""
    hover = reference_sweep[reference_sweep["policy"] == "hover_oracle"].set_index("wind_speed")["r_fair"]
    normalised = {}
    for arm in data.arms:
        table = data.sweep[data.sweep["arm"] == arm].pivot(index="seed", columns="wind_speed", values="r_fair")
        normalised[arm] = table.to_numpy() / hover.loc[table.columns].to_numpy()[None, :]
    taus = np.linspace(0.5, 1.1, 61)
    profiles = stats.performance_profiles(normalised, taus)
    colours = _arm_colours(data.arms)
    figure = Figure(figsize=FIGURE_SIZE)
    ax = figure.subplots()
    rows = []
    for arm, band in profiles.items():
        ax.plot(taus, band[0], color=colours[arm], label=arm)
        ax.fill_between(taus, band[1], band[2], color=colours[arm], alpha=0.2)
        rows += [{"arm": arm, "tau": t, "fraction": f, "low": lo, "high": hi}
                 for t, f, lo, hi in zip(taus, *band, strict=True)]
    ax.set_xlabel("tau (R_fair / hover_oracle's, per wind speed)")
    ax.set_ylabel("fraction of (seed, wind speed) runs > tau")
    ax.legend(fontsize=8)
    figure.tight_layout()
    return figure, pd.DataFrame(rows)


def time_to_target_figure(ttt: pd.DataFrame, arms: Sequence[str], budget_episodes: float) -> Figure:
    """Each seed's time-to-target (episodes, and minutes on the right); seeds that never reach
    it sit at the right edge, marked x."""
    figure = Figure(figsize=(10.0, 3.5))
    by_episodes, by_minutes = figure.subplots(1, 2, sharey=True)
    limit_minutes = max([m for m in ttt["minutes"] if math.isfinite(m)] or [1.0]) * 1.1
    for k, arm in enumerate(arms):
        rows = ttt[ttt["arm"] == arm]
        jitter = (np.arange(len(rows)) - len(rows) / 2) * 0.05
        for ax, column, edge in ((by_episodes, "episodes", budget_episodes * 1.05),
                                 (by_minutes, "minutes", limit_minutes)):
            values = rows[column].to_numpy(dtype=float)
            reached = np.isfinite(values)
            ax.scatter(values[reached], k + jitter[reached], color=colour(k))
            ax.scatter(np.full((~reached).sum(), edge), k + jitter[~reached], color=colour(k), marker="x")
    by_episodes.set_yticks(range(len(arms)), arms, fontsize=8)
    by_episodes.set_xlabel("training episodes to target (x: not reached)")
    by_minutes.set_xlabel("wall-clock minutes to target")
    figure.suptitle(f"time to {TARGET_FRACTION:.0%} of hover_oracle's R_fair on eval-a and eval-b", fontsize=9)
    figure.tight_layout()
    return figure


# --- the report ----------------------------------------------------------------------------------


def frame_table(frame: pd.DataFrame) -> str:
    """A DataFrame as a markdown table, its values as they print (cells here are preformatted)."""
    return markdown_table(frame.to_dict("records"), list(frame.columns), formatter=str)


def machine_line() -> str:
    """CPU model and count of this machine (where the report is written)."""
    return f"{cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def study_wall_clock(data: StudyData) -> float:
    """Minutes from the first trial's creation to the last final evaluation (trials copied from
    another study with `--reuse` left out)."""
    created, ended = [], []
    for trial in data.spec.trials():
        run = RunDir(trial.run_dir(data.study_dir))
        if trial.key in data.reused:
            continue
        if run.finished() and info_file(run).exists():
            created.append(datetime.datetime.fromisoformat(run.manifest()["created"]).timestamp())
            ended.append(info_file(run).stat().st_mtime)
    return (max(ended) - min(created)) / 60 if created else math.nan


def paper_cost_estimate(data: StudyData) -> pd.DataFrame:
    """Estimated wall-clock of one `paper`-preset trial per arm on this machine, scaled from the
    measured rates: gradient updates per second (TD3) or environment steps per second (PPO)."""
    rows = []
    for arm in data.arms:
        spent = data.budgets[data.budgets["arm"] == arm]
        arm_config = data.spec.arm_config(arm, 0)
        paper = make_train_config("paper", run__algo=arm_config.run.algo, run__mode=arm_config.run.mode)
        transitions = paper.total_steps
        if arm_config.run.algo == "td3":
            per_second = (spent["gradient_steps"] / spent["wall_seconds"]).median()
            utd = 1.0 if arm_config.run.mode == "centralized" else 1.0 / arm_config.env.n_uavs
            hours = transitions * utd / per_second / 3600
            basis = f"{per_second:.0f} gradient updates/s measured, {transitions * utd:.3g} updates"
        else:
            per_second = (spent["env_steps"] / spent["wall_seconds"]).median()
            hours = transitions / per_second / 3600
            basis = f"{per_second:.0f} env steps/s measured, {transitions:.3g} steps"
        rows.append({"arm": arm, "paper episodes": paper.run.episodes, "estimated hours per trial": f"{hours:.1f}",
                     "basis": basis})
    return pd.DataFrame(rows)


def reused_trials(study_dir: Path) -> dict[str, str]:
    """{"<arm>/seed_<k>": source run directory} of the trials `--reuse` copied into the study."""
    engine = study_dir / "engine.json"
    return json.loads(engine.read_text()).get("reused", {}) if engine.is_file() else {}


def write_study_report(study_dir: str | os.PathLike, episodes: int = FINAL_EPISODES, progress: bool = True) -> Path:
    """Write ``DIR/report/`` (tables, CSVs, figures, report.md); returns the report.md path."""
    data = collect(study_dir, episodes, progress)
    out = data.study_dir / "report"
    out.mkdir(exist_ok=True)
    env = data.spec.arm_config(data.arms[0], data.spec.seeds[0]).env
    train_config = data.spec.arm_config(data.arms[0], data.spec.seeds[0])
    references, reference_sweep = reference_scores(env, episodes)
    targets = hover_targets(env, train_config.run.eval_episodes)
    aggregates = aggregate_table(data)
    pairs = comparisons(data)
    ttt = time_to_target(data.curves, targets)
    claims = paper_claims(data, ttt)
    profile_figure, profiles = performance_profile_figure(data, reference_sweep)

    write_frame(data.scores, out / "scores.csv")
    write_frame(data.curves, out / "curves.csv")
    write_frame(pd.concat([data.sweep, reference_sweep.rename(columns={"policy": "arm"})], ignore_index=True),
                out / "sweep.csv")
    write_frame(data.budgets, out / "budgets.csv")
    write_frame(ttt, out / "time_to_target.csv")
    write_frame(aggregates, out / "aggregates.csv")
    write_frame(pairs, out / "comparisons.csv")
    write_frame(claims, out / "claims.csv")
    write_frame(profiles, out / "performance_profiles.csv")
    save_figure(final_scores_figure(aggregates, references), out / "final_scores.png")
    save_figure(sample_efficiency_figure(data), out / "sample_efficiency.png")
    save_figure(per_seed_figure(data), out / "per_seed_curves.png")
    save_figure(wind_resilience_figure(data, reference_sweep), out / "wind_resilience.png")
    save_figure(profile_figure, out / "performance_profile.png")
    save_figure(time_to_target_figure(ttt, data.arms, train_config.run.episodes), out / "time_to_target.png")
    report = out / "report.md"
    atomic_write_text(report, _markdown(data, aggregates, pairs, ttt, claims, references, targets, episodes))
    atomic_write_text(out / "report.json", json.dumps(
        {"study": data.spec.to_dict(), "episodes": episodes, "missing": data.missing, "machine": machine_line(),
         "env": config_to_dict(env)}, indent=2, default=str) + "\n")
    return report


def _markdown(data: StudyData, aggregates: pd.DataFrame, pairs: pd.DataFrame, ttt: pd.DataFrame,
              claims: pd.DataFrame, references: pd.DataFrame, targets: np.ndarray, episodes: int) -> str:
    spec = data.spec
    budgets = data.budgets.groupby("arm", sort=False).agg(
        seeds=("seed", "count"), episodes=("episodes", "median"), env_steps=("env_steps", "median"),
        gradient_updates=("gradient_steps", "median"), minutes_median=("wall_seconds", lambda s: s.median() / 60),
        minutes_min=("wall_seconds", lambda s: s.min() / 60), minutes_max=("wall_seconds", lambda s: s.max() / 60))
    budgets["updates_per_episode"] = budgets["gradient_updates"] / budgets["episodes"]
    budgets = budgets.loc[data.arms].reset_index()
    for column in ("minutes_median", "minutes_min", "minutes_max", "updates_per_episode"):
        budgets[column] = budgets[column].map(lambda v: f"{v:.1f}")
    for column in ("episodes", "env_steps", "gradient_updates"):
        budgets[column] = budgets[column].map(lambda v: f"{v:.0f}")
    budgets = budgets.rename(columns={"env_steps": "transitions"})
    aggregate_cells = aggregates.assign(
        IQM=[_fmt(r.iqm, r.iqm_low, r.iqm_high) for r in aggregates.itertuples()],
        mean=[_fmt(r.mean, r.mean_low, r.mean_high) for r in aggregates.itertuples()])
    wide = aggregate_cells.pivot(index="arm", columns="scenarios", values="IQM").loc[data.arms]
    wide_mean = aggregate_cells.pivot(index="arm", columns="scenarios", values="mean").loc[data.arms]
    final = pd.DataFrame({"arm": data.arms, "seeds": [int(budgets.set_index("arm").loc[a, "seeds"]) for a in data.arms],
                          "IQM eval-a": wide["eval-a"].to_numpy(), "IQM eval-b": wide["eval-b"].to_numpy(),
                          "IQM pooled": wide["pooled"].to_numpy(), "mean pooled": wide_mean["pooled"].to_numpy()})
    refs = references.pivot(index="policy", columns="scenario", values="r_fair").reset_index()
    refs["pooled"] = refs[list(EVAL_SCENARIOS)].mean(axis=1)
    refs = refs.round(2)
    pair_cells = pairs.assign(**{"P(x > y)": [_fmt(r.p_x_better, r.low, r.high, 2) for r in pairs.itertuples()]})[
        ["x", "y", "P(x > y)", "verdict"]] if len(pairs) else pairs
    per_seed = data.scores.pivot_table(index=["arm", "seed"], columns="scenario", values="r_fair").round(2)
    per_seed = per_seed.join(ttt.set_index(["arm", "seed"])[["episodes", "minutes"]].rename(
        columns={"episodes": "episodes to target", "minutes": "minutes to target"}).round(1)).reset_index()
    ttt_summary = ttt.groupby("arm", sort=False).agg(
        reached=("reached", lambda s: f"{int(s.sum())}/{len(s)}"),
        median_episodes=("episodes", "median"), median_minutes=("minutes", "median")).reset_index().round(1)
    missing = (f"**Missing: {len(data.missing)} trials have not finished** ({', '.join(data.missing)}); every "
               f"number below leaves them out. Continue with `uav-marl study resume {data.study_dir}`.\n\n"
               if data.missing else "")
    cost = paper_cost_estimate(data)
    reuse_note = (f"Copied from another study with `--reuse` (trained by it, so their wall-clock is that "
                  f"study's, under its load): {', '.join(f'{t} (from {src})' for t, src in data.reused.items())}."
                  if data.reused else "")
    lines = [
        f"# Study `{spec.name}`", "",
        missing + f"{len(data.scores) // len(EVAL_SCENARIOS)} finished trials: arms {', '.join(data.arms)} x seeds "
        f"{', '.join(map(str, sorted(data.scores['seed'].unique())))} (the spec's seeds: "
        f"{', '.join(map(str, spec.seeds))}) on the `{spec.train_preset}` training preset (every arm's resolved "
        f"config is its trials' `config.yaml`). Machine: {machine_line()}; study wall-clock "
        f"{study_wall_clock(data):.0f} min, trials {os.cpu_count()} at a time, one CPU and one torch thread each.",
        "", *([reuse_note, ""] if reuse_note else []), *([code_note(data.code), ""] if data.code else []),
        f"Final evaluation: each trial's final model, {episodes} episodes per scenario on the fixed evaluation "
        f"seed ({EVAL_SEED}), deterministic actions; a trial's score per scenario is its mean R_fair. Intervals "
        f"are 95% stratified-bootstrap intervals (rliable, {stats.REPS} replications) over seeds; IQM is the "
        "interquartile mean over (seed, scenario) scores.", "",
        "## Budgets", "",
        "Arms are compared at equal training episodes. Gradient updates per episode are matched too: a shared "
        "policy sees one transition per UAV, so the shared arms divide TD3's update-to-data ratio (and multiply "
        "PPO's minibatch) by the UAV count. Wall-clock is what each trial spent, with other trials (and other "
        "work) sharing the machine.", "",
        frame_table(budgets), "",
        "## Final R_fair", "", frame_table(final), "",
        "Controllers on the same episodes (mean R_fair; deterministic, no seeds):", "",
        frame_table(refs), "", "![final scores](final_scores.png)", "",
        "## Comparisons (probability of improvement, pooled final R_fair)", "",
        "P(x > y) is the probability that a random seed of x scores above a random seed of y, averaged over "
        "eval-a and eval-b; the verdict names a winner only when its interval excludes 0.5.", "",
        frame_table(pair_cells) if len(pairs) else "(no compare pairs)", "",
        "## The paper's claims (Sec. V)", "",
        *([frame_table(claims[["mode", "claim", "measurement", "verdict"]]), "",
           "Training reward is that of each algorithm's behaviour policy (TD3: the actor plus its decaying "
           "Gaussian noise; PPO: its stochastic policy), as in the paper's Fig. 2(a); every other row uses the "
           f"final models' deterministic actions. A verdict needs at least {MIN_SEEDS} seeds per arm.", ""]
          if len(claims) else
          ["Not judged here: the claims compare TD3 with PPO (or centralized with parameter-shared), and this "
           "study has no such pair of arms.", ""]),
        "## Sample efficiency", "",
        "![sample efficiency](sample_efficiency.png)", "",
        "Every seed, so nothing hides behind the aggregate:", "", "![per-seed curves](per_seed_curves.png)", "",
        "## Time to target", "",
        f"Target: {TARGET_FRACTION:.0%} of hover_oracle's R_fair on both eval-a and eval-b at a training evaluation "
        f"({targets[0]:.2f} / {targets[1]:.2f}). Not reached counts as infinite.", "",
        frame_table(ttt_summary), "", "![time to target](time_to_target.png)", "",
        "## Wind resilience", "",
        "R_fair of each final model minus hover_oracle's at the same mean wind speed (all wind components on), "
        "mean over seeds with its 95% interval; performance profiles normalise by hover_oracle per wind speed.", "",
        "![wind resilience](wind_resilience.png)", "", "![performance profile](performance_profile.png)", "",
        "## Per seed", "", frame_table(per_seed), "",
        "## The `paper` study (not run here)", "",
        "`uav-marl study run paper` trains the same arms at the paper's budget (46,000 episodes of one world, "
        "TD3 at one update per transition). Estimated cost per trial on this machine, from the rates measured "
        "in this study (two trials at a time and whatever else ran beside them: alone, a trial runs faster):",
        "", frame_table(cost), "",
        "Launch it on a cluster: start Ray on every node (`ray start --head` on one, `ray start --address "
        "HEAD:6379` on the others), then on the head `uav-marl study run paper --out /shared/studies/paper "
        "--address HEAD:6379 --storage /shared/ray-results` (or an `s3://` / `gs://` URI); `--out` must be a "
        "path every node sees. One trial takes one CPU; `uav-marl study resume` continues it after an "
        "interruption.", "",
        "Files: `scores.csv`, `curves.csv`, `sweep.csv`, `budgets.csv`, `time_to_target.csv`, `aggregates.csv`, "
        "`comparisons.csv`, `claims.csv`, `performance_profiles.csv`.", "",
    ]
    return "\n".join(lines)
