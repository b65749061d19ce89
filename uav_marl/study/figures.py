"""The study report's figures: final scores, sample efficiency, every seed's curve, wind
resilience, performance profiles and time to target (matplotlib Figures, saved by the report)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uav_marl.evaluation import SWEEP_APART
from uav_marl.evaluation_targets import TARGET_FRACTION
from uav_marl.render import colour
from uav_marl.study import stats
from uav_marl.study.collect import ON_STATION, StudyData, curve_tensor

FIGURE_SIZE = (8.0, 5.0)


def _arm_colours(arms: Sequence[str]) -> dict[str, str]:
    return {arm: colour(k) for k, arm in enumerate(arms)}


def final_scores_figure(aggregates: pd.DataFrame, references: pd.DataFrame) -> Figure:
    """IQM of final R_fair with 95% intervals per arm, for eval-a, eval-b and pooled: the episode
    average (filled) and on station (open, where the arm came on station), with hover_oracle's."""
    groups = list(dict.fromkeys(aggregates["scenarios"]))
    figure = Figure(figsize=(9.0, 3.2))
    axes = figure.subplots(1, len(groups), sharex=True)
    hover = references[references["policy"] == "hover_oracle"]
    for ax, group in zip(np.atleast_1d(axes), groups, strict=True):
        for metric, marker, line, label in (("r_fair", "o", "--", "episode average"),
                                            (ON_STATION, "s", ":", "on station")):
            rows = aggregates[(aggregates["scenarios"] == group) & (aggregates["metric"] == metric)]
            y = np.arange(len(rows))
            iqm, low, high = (rows[column].to_numpy(float) for column in ("iqm", "iqm_low", "iqm_high"))
            ax.errorbar(iqm, y, xerr=[iqm - low, high - iqm], fmt=marker,
                        mfc="none" if metric == ON_STATION else None, capsize=3, label=label)
            value = (hover if group == "pooled" else hover[hover["scenario"] == group])[metric].mean(skipna=False)
            if np.isfinite(value):
                ax.axvline(value, color="grey", ls=line, lw=1, label=f"hover_oracle, {label}")
        ax.set_yticks(y, rows["arm"], fontsize=8)
        ax.set_title(group, fontsize=9)
        ax.set_xlabel("final R_fair (IQM, 95% CI)", fontsize=8)
    np.atleast_1d(axes)[0].legend(fontsize=6)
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


def in_progress_figure(data: StudyData) -> Figure:
    """One panel per arm with trials still training: each such seed's evaluation curve so far (mean
    of eval-a and eval-b), over every finished arm's IQM curve (dashed)."""
    arms = list(dict.fromkeys(data.in_progress["arm"]))
    colours = _arm_colours(list(dict.fromkeys([*data.arms, *arms])))
    finished = {}
    for other in data.arms:
        episodes, tensor = curve_tensor(data.curves, other)
        finished[other] = episodes, [stats.iqm(tensor[..., k]) for k in range(len(episodes))]
    figure = Figure(figsize=(4.5 * len(arms), 3.4))
    axes = np.atleast_1d(figure.subplots(1, len(arms), sharey=True))
    for ax, arm in zip(axes, arms, strict=True):
        for other, (episodes, iqms) in finished.items():
            ax.plot(episodes, iqms, color=colours[other], ls="--", lw=1, label=f"{other} (finished, IQM)")
        rows = data.in_progress[data.in_progress["arm"] == arm].groupby(["seed", "episode"], as_index=False)[
            "r_fair"].mean()
        for k, (seed, group) in enumerate(rows.groupby("seed")):
            ax.plot(group["episode"], group["r_fair"], color=colour(k), lw=1, marker="o", ms=2,
                    label=f"seed {seed} (training)")
        ax.set_title(f"{arm}: trials still training", fontsize=9)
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
    interval per arm, the controllers as dashed lines (but `SWEEP_APART`)."""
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
        if name in SWEEP_APART:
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

