"""The reproduction report: the paper's figures, trajectories, the wind-resilience curve, and
one table of every policy and controller next to the paper's reported values.

Figures are drawn with matplotlib's object API on Agg canvases (no display needed) and saved
atomically; `build_report` writes them with a ``report.md`` that links them.
`report_from_folders` refuses an evaluation that did not evaluate the runs it is given (it
compares the runs' model checksums with those the evaluation recorded), so curves and table
rows cannot come from different runs.

A report folder is marked by ``report.json`` (which files the report wrote): ``--out`` must be
new, empty, or such a folder, and never inside a run directory. Writing a report there replaces
the earlier one's files and removes those this one does not write; other files are left alone.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uav_marl.config import ConfigError, EnvConfig, atomic_path, atomic_write_text, config_from_dict
from uav_marl.core.wind import wind_profile
from uav_marl.evaluation import SWEEP_APART
from uav_marl.evaluation_dir import (
    SUMMARY_METRICS,
    EvaluationDir,
    Trajectory,
    check_writable_folder,
    training_note,
    training_notes,
)
from uav_marl.render import colour
from uav_marl.tables import markdown_table
from uav_marl.train.config import TrainConfig
from uav_marl.train.rundir import ModelCopy, RunDir

PAPER_VALUES = {"td3": {"r_fair": 22.0, "reward": 0.65}, "ppo": {"r_fair": 16.0}}
"""The paper's reported evaluation values (Fig. 2 c, d): TD3 about 22 and 0.65, PPO about 16."""
FIGURE_SIZE = (8.0, 6.0)
DPI = 100
RESILIENCE_REFERENCE = "hover_oracle"
"""The policy the wind-resilience figure measures the others against."""
REPORT_INFO = "report.json"
"""Marks a folder as a report of `build_report` and lists the files it wrote."""
REPORT_WRITER = "uav-marl report"
REPORT_FILE = re.compile(r"(report|comparison)\.md|[A-Za-z0-9_][A-Za-z0-9_.-]*\.png")
"""The names of the files a report writes (besides report.json): the only ones it removes."""


def _report_files(out: Path) -> set[str] | None:
    """The files the report in `out` recorded (None: `out` holds no report of ours)."""
    try:
        info = json.loads((out / REPORT_INFO).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or info.get("written_by") != REPORT_WRITER or not isinstance(info.get("files"), list):
        return None
    return {name for name in info["files"] if isinstance(name, str) and REPORT_FILE.fullmatch(name)}


def check_report_out(out: str | os.PathLike) -> set[str]:
    """Raise unless a report may be written into `out`: a new or empty folder, or an earlier
    report (its files are returned), not inside a run directory, and writable."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: is a file; choose a folder for the report")
    run = RunDir.containing(out)
    if run is not None:
        raise ConfigError(f"{out}: is inside the run directory {run.path}; write the report outside run directories "
                          "(a run directory holds only what its training writes)")
    check_writable_folder(out)
    if not out.is_dir() or not any(out.iterdir()):
        return set()
    previous = _report_files(out)
    if previous is None:
        raise ConfigError(f"{out}: exists and holds other files, not a report of uav-marl report (no {REPORT_INFO}); "
                          "choose a new or empty folder")
    return previous


def _record_report(out: Path, files: Sequence[str]) -> None:
    atomic_write_text(out / REPORT_INFO, json.dumps({"written_by": REPORT_WRITER, "files": sorted(files)},
                                                    indent=2) + "\n")


def save_figure(figure: Figure, path: str | os.PathLike) -> Path:
    """Render `figure` to PNG at `path` atomically."""
    path = Path(path)
    FigureCanvasAgg(figure)
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=DPI)
    return path


def wind_figure(config: EnvConfig, steps: int = 256, seed: int = 0) -> Figure:
    """The paper's Fig. 1: the four wind input profiles (speed along the mean direction, m/s)."""
    profile = wind_profile(config.wind, steps=steps, seed=seed, direction_deg=0.0)
    figure = Figure(figsize=FIGURE_SIZE)
    axes = figure.subplots(2, 2, sharex=True)
    panels = (("(a) constant", profile.constant), ("(b) shear", profile.shear), ("(c) gust", profile.gust),
              ("(d) turbulence (x and y)", profile.turbulence))
    t = np.arange(steps)
    for ax, (title, values) in zip(axes.ravel(), panels, strict=True):
        ax.plot(t, values[:, 0, 0], lw=1.2, label="x")
        if title.startswith("(d)"):
            ax.plot(t, values[:, 0, 1], lw=1.0, alpha=0.7, label="y")
            ax.legend(fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("wind (m/s)", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("step", fontsize=8)
    figure.suptitle("Wind input profiles", fontsize=10)
    figure.tight_layout()
    return figure


def _band(ax: Any, x: np.ndarray, mean: np.ndarray, low: np.ndarray, high: np.ndarray, label: str, c: str) -> None:
    ax.plot(x, mean, color=c, lw=1.4, label=label)
    ax.fill_between(x, low, high, color=c, alpha=0.2, lw=0)


def _training_curve(train: pd.DataFrame, metric: str, bins: int = 60) -> tuple[np.ndarray, ...]:
    """Mean and spread (10th-90th percentile over runs and worlds) of `metric` in episode bins."""
    edges = np.linspace(0, train["episode"].max(), bins + 1)
    groups = train.groupby(np.digitize(train["episode"], edges[1:-1]))
    values = groups[metric]
    return (groups["episode"].mean().to_numpy(float), values.mean().to_numpy(), values.quantile(0.1).to_numpy(),
            values.quantile(0.9).to_numpy())


def training_figure(runs: Mapping[str, Sequence[Mapping[str, pd.DataFrame]]]) -> Figure:
    """The paper's Fig. 2: (a) training reward, (b) training R_fair, (c) evaluation reward,
    (d) evaluation R_fair, per algorithm with the spread across seeds, worlds and episodes.

    Args:
        runs: algorithm label -> list of runs, each {"train": DataFrame, "eval": DataFrame}.
    """
    figure = Figure(figsize=FIGURE_SIZE)
    axes = figure.subplots(2, 2, sharex=True)
    for i, (label, group) in enumerate(runs.items()):
        c = colour(i)
        train = pd.concat([r["train"] for r in group], ignore_index=True)
        evaluation = pd.concat([r["eval"] for r in group], ignore_index=True)
        for ax, metric in ((axes[0, 0], "reward"), (axes[0, 1], "r_fair")):
            _band(ax, *_training_curve(train, metric), label=label, c=c)
        for ax, metric in ((axes[1, 0], "reward"), (axes[1, 1], "r_fair")):
            stats = evaluation.groupby("episode")[metric]
            x = np.asarray(stats.mean().index, dtype=float)
            _band(ax, x, stats.mean().to_numpy(), stats.min().to_numpy(), stats.max().to_numpy(), label=label, c=c)
    titles = ("(a) training reward", "(b) training R_fair", "(c) evaluation reward (eval-a, eval-b)",
              "(d) evaluation R_fair (eval-a, eval-b)")
    for ax, title in zip(axes.ravel(), titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("training episode", fontsize=8)
    figure.tight_layout()
    return figure


def trajectory_figure(trajectories: Mapping[str, Trajectory], config: EnvConfig, scenario: str) -> Figure:
    """Per-UAV paths (one panel per policy) over the hotspot tracks, for one scenario."""
    n = len(trajectories)
    cols = min(n, 4)
    rows = -(-n // cols)
    figure = Figure(figsize=(2.6 * cols, 3.6 * rows))
    axes = np.atleast_1d(figure.subplots(rows, cols, squeeze=False)).ravel()
    world = config.world
    for ax, (name, trajectory) in zip(axes, trajectories.items(), strict=False):
        for d in range(trajectory.uav_position.shape[1]):
            c = colour(d)
            ax.plot(trajectory.hotspot_centre[:, d, 0], trajectory.hotspot_centre[:, d, 1], color=c, lw=3, alpha=0.25)
            ax.plot(trajectory.uav_position[:, d, 0], trajectory.uav_position[:, d, 1], color=c, lw=1.0)
            ax.plot(*trajectory.uav_position[0, d], marker="o", color=c, ms=4)
            ax.plot(*trajectory.uav_position[-1, d], marker="^", color=c, ms=6, mec="black", mew=0.5)
        ax.set_xlim(world.x_min, world.x_max)
        ax.set_ylim(world.y_min, world.y_max)
        ax.set_aspect("equal")
        ax.set_title(f"{name}\nR_fair {trajectory.r_fair[1:].mean():.1f}", fontsize=8)
        ax.tick_params(labelsize=6)
    for ax in axes[n:]:
        ax.set_axis_off()
    figure.suptitle(f"UAV trajectories ({scenario}; o start, ^ end; wide lines: hotspot tracks)", fontsize=9)
    figure.tight_layout()
    return figure


def relative_sweep(sweep: pd.DataFrame, reference: str = RESILIENCE_REFERENCE,
                   metric: str = "r_fair") -> pd.DataFrame:
    """Each policy's `metric` minus the reference's on the same episode (same wind speed,
    scenario and episode index: every policy meets the same episodes), one row per episode
    with the columns policy, wind_speed, scenario, episode and ``<metric>_vs_reference``."""
    keys = ["wind_speed", "scenario", "episode"]
    base = sweep[sweep["policy"] == reference].set_index(keys)[metric]
    if base.empty:
        raise ConfigError(f"the sweep has no '{reference}' rows to compare against")
    others = sweep[sweep["policy"] != reference]
    joined = others.join(base.rename("reference"), on=keys, how="inner")
    if len(joined) != len(others):
        raise ConfigError(f"the sweep's episodes of some policies have no '{reference}' episode to pair with")
    joined[f"{metric}_vs_reference"] = joined[metric] - joined["reference"]
    return joined[["policy", *keys, f"{metric}_vs_reference"]].reset_index(drop=True)


def sweep_figure(sweep: pd.DataFrame, reference: str = RESILIENCE_REFERENCE,
                 apart: Sequence[str] = SWEEP_APART) -> Figure:
    """Wind resilience: each policy's R_fair minus `reference`'s on the same episodes, against
    the mean wind speed (mean and range over episodes), so that differences between policies
    stay visible next to one that collapses. Without the reference: absolute R_fair.

    The learned policies and oracles share the first panel; the policies in `apart` (static),
    far below the rest, get a second panel with an axis of their own (none when absent)."""
    relative = reference in set(sweep["policy"])
    frame = relative_sweep(sweep, reference) if relative else sweep
    value = "r_fair_vs_reference" if relative else "r_fair"
    names = list(dict.fromkeys(frame["policy"]))
    panels = [group for group in ([n for n in names if n not in apart], [n for n in names if n in apart]) if group]
    figure = Figure(figsize=FIGURE_SIZE)
    axes = figure.subplots(1, len(panels), squeeze=False, width_ratios=[2, 1][:len(panels)])[0]
    for ax, group in zip(axes, panels, strict=True):
        for name in group:
            stats = frame[frame["policy"] == name].groupby("wind_speed")[value]
            _band(ax, np.asarray(stats.mean().index, float), stats.mean().to_numpy(), stats.min().to_numpy(),
                  stats.max().to_numpy(), label=name, c=colour(names.index(name)))
        if relative:
            ax.axhline(0.0, color="black", lw=1.0, ls="--", label=f"{reference} (reference)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8 if ax is axes[0] else 7)
    axes[0].set_xlabel("mean wind speed |v0| (m/s), the paper's wind components", fontsize=8)
    for ax in axes[1:]:
        ax.set_xlabel("mean wind speed |v0| (m/s)", fontsize=8)
    axes[0].set_ylabel(f"R_fair minus {reference}'s, same episodes (eval-a, eval-b)" if relative
                       else "R_fair (eval-a, eval-b)")
    axes[0].set_title(f"Wind resilience relative to {reference}" if relative else "Wind resilience")
    if len(panels) > 1:
        axes[1].set_title(f"{', '.join(panels[1])}: its own axis\n(far below the rest)", fontsize=9)
    figure.tight_layout()
    return figure


def comparison_table(summary: pd.DataFrame, algorithms: Mapping[str, str], metrics: Sequence[str] = SUMMARY_METRICS,
                     wind: str | None = None, policy_notes: Mapping[str, str] | None = None) -> str:
    """Markdown: every policy and controller on eval-a and eval-b together, with the paper's values.

    Args:
        summary: `summarize` output grouped by policy (and wind) over the evaluation scenarios.
        algorithms: policy name -> 'td3' / 'ppo' for trained policies (their paper values).
        wind: the wind preset to show (default: the first one in the summary).
        policy_notes: policy name -> a note shown beside it (an unfinished run's `training_note`).
    """
    policy_notes = policy_notes or {}
    rows = summary if "wind" not in summary else summary[summary["wind"] == (wind or summary["wind"].iloc[0])]
    header = ["policy", *metrics, "paper (R_fair / reward)"]
    cells = []
    for _, row in rows.iterrows():
        paper = PAPER_VALUES.get(algorithms.get(row["policy"], ""), {})
        paper_cell = " / ".join(f"~{paper[k]:g}" if k in paper else "-" for k in ("r_fair", "reward")) if paper else "-"
        name = str(row["policy"])
        cells.append({"policy": f"{name} ({policy_notes[name]})" if name in policy_notes else name,
                      header[-1]: paper_cell,
                      **{m: f"{row[m]:.3g} [{row[m + '_low']:.3g}, {row[m + '_high']:.3g}]" for m in metrics}})
    return markdown_table(cells, header, formatter=str)


def build_report(out: str | os.PathLike, config: EnvConfig, runs: Mapping[str, Sequence[Mapping[str, pd.DataFrame]]],
                 summary: pd.DataFrame, algorithms: Mapping[str, str],
                 trajectories: Mapping[str, Mapping[str, Trajectory]], sweep: pd.DataFrame | None,
                 notes: Sequence[str] = (), policy_notes: Mapping[str, str] | None = None) -> Path:
    """Write every figure and ``report.md`` into `out`; returns the report's path (`notes`: lines
    above the table; `policy_notes`: see `comparison_table`).

    `out` is new, empty or an earlier report (`check_report_out`): report.json is written first
    (so that an interrupted report is still known as one), the earlier report's files that this
    one does not write are removed, and report.json is written again last, listing this one's."""
    out = Path(out)
    previous = check_report_out(out)
    figures = {"fig1_wind_profiles.png": wind_figure(config)}
    if runs:
        figures["fig2_training.png"] = training_figure(runs)
    for scenario, by_policy in trajectories.items():
        figures[f"trajectories_{scenario}.png"] = trajectory_figure(by_policy, config, scenario)
    if sweep is not None and len(sweep):
        figures["wind_resilience.png"] = sweep_figure(sweep)
    files = [*figures, "comparison.md", "report.md"]
    out.mkdir(parents=True, exist_ok=True)
    _record_report(out, sorted(previous | set(files)))
    for name, figure in figures.items():
        save_figure(figure, out / name)
    table = comparison_table(summary, algorithms, policy_notes=policy_notes)
    atomic_write_text(out / "comparison.md", table + "\n")
    sections = ["# uav-marl reproduction report", "", *notes, "",
                "## Evaluation (eval-a and eval-b, mean [95% bootstrap interval])", "", table, ""]
    apart = [name for name in SWEEP_APART if sweep is not None and name in set(sweep["policy"])]
    captions = {"fig1_wind_profiles.png": "Fig. 1: wind input profiles",
                "fig2_training.png": "Fig. 2: TD3 vs PPO during training and evaluation",
                "wind_resilience.png": f"R_fair against the mean wind speed, relative to {RESILIENCE_REFERENCE}"
                + (f" ({', '.join(apart)}, far below the rest, in a panel of its own)" if apart else "")}
    for name in figures:
        caption = captions.get(name, name.removesuffix(".png").replace("_", " "))
        sections += [f"## {caption}", "", f"![{name}]({name})", ""]
    report = out / "report.md"
    atomic_write_text(report, "\n".join(sections))
    for name in sorted(previous - set(files)):  # the earlier report's, which this one did not write
        stale = out / name
        if stale.is_symlink() or stale.is_file():
            stale.unlink()
    _record_report(out, files)
    return report


def _label(config: TrainConfig, modes: set[str]) -> str:
    """'TD3' / 'PPO', with the mode when the report mixes centralized and shared runs."""
    label = config.algorithm.title
    return f"{label} ({config.run.mode})" if len(modes) > 1 else label


def evaluated_run(run: RunDir, info: Mapping[str, Any], evaluation: EvaluationDir) -> tuple[str, ModelCopy]:
    """The label under which `evaluation` evaluated `run`'s current model, and that model, or a
    one-line ConfigError: the report must not put curves of one run next to table rows of another."""
    model = run.read_model()
    digest = model.trained_sha256  # the same model, whether a study's trial or its archive's acting policy
    recorded = info.get("runs")
    if not isinstance(recorded, dict):
        raise ConfigError(f"{evaluation.path} does not record which runs it evaluated (an older uav-marl wrote it); "
                          "evaluate again")
    for label, source in recorded.items():
        if isinstance(source, dict) and source.get("trained_sha256", source.get("model_sha256")) == digest:
            return label, model
    raise ConfigError(f"{evaluation.path} did not evaluate the run {run.path} (its model {digest[:12]}... is not "
                      "among the evaluated ones); evaluate it, or leave it out of --runs")


def report_from_folders(evaluation: str | os.PathLike, runs: Sequence[str | os.PathLike],
                        out: str | os.PathLike) -> Path:
    """Build the report from an evaluation folder and run directories; returns report.md.

    Raises:
        ConfigError: (one line) the evaluation or a run is missing or unreadable, a run is
            given twice, the evaluation did not evaluate a given run's model, or `out` is a
            file, a folder holding other files than an earlier report, or inside a run directory.
    """
    folder = EvaluationDir(evaluation).check()
    info = folder.info()
    out = Path(out)
    check_report_out(out)
    run_dirs = [RunDir(r).check_run() for r in runs]
    resolved = [r.path.resolve() for r in run_dirs]
    twice = sorted({str(r) for r in resolved if resolved.count(r) > 1})
    if twice:
        raise ConfigError(f"--runs: {', '.join(twice)} given more than once; list each run once")
    evaluated = {run: evaluated_run(run, info, folder) for run in run_dirs}
    config = config_from_dict(info["env"])
    summary = folder.summary_eval_scenarios()
    sweep = folder.sweep()
    trajectories = folder.trajectories()
    run_configs = {run: run.config() for run in run_dirs}
    modes = {c.run.mode for c in run_configs.values()}
    curves: dict[str, list[dict[str, pd.DataFrame]]] = {}
    policy_notes = training_notes(info.get("runs"))
    notes = [f"Evaluation: {info['episodes']} episodes per policy and scenario ({', '.join(info['scenarios'])}), "
             f"wind {', '.join(info['winds'])}, evaluation seed {info['seed']}; intervals are 95% percentile "
             "bootstrap intervals of the mean over episodes. The table pools eval-a and eval-b."]
    for run, run_config in run_configs.items():
        curves.setdefault(_label(run_config, modes), []).append({"train": run.train_metrics(),
                                                                 "eval": run.eval_metrics()})
        env, algorithm = run_config.env, run_config.algorithm
        label, model = evaluated[run]
        budget = run_config.run.episodes
        note = training_note({"finished": model.finished, "episodes": model.episodes, "planned_episodes": budget})
        if note is not None:
            policy_notes[label] = note
        steps = env.episode.max_steps
        if model.finished and model.episodes == budget:
            trained = f"{budget} episodes of {steps} steps"
        else:
            state = "stopped early" if model.finished else "unfinished: the model of its latest checkpoint"
            trained = f"{model.episodes} of {budget} episodes of {steps} steps ({state})"
        warmup = algorithm.warmup_note(run_config)
        warmup = f", {warmup}" if warmup else ""
        notes.append(f"Run `{label}` ({run.name}): {algorithm.title} {run_config.run.mode}, "
                     f"{trained}, "
                     f"{run_config.run.num_worlds} worlds, seed {run_config.run.seed}{warmup}, "
                     f"action mapping '{env.uavs.action_mapping}', reward "
                     f"'{env.reward.kind}' (c_s = {env.reward.slope:g}, c_m = {env.reward.midpoint:g}).")
    notes.append("Paper values (Fig. 2 c, d) come from 46k episodes of training; compare budgets before numbers.")
    return build_report(out, config, curves, summary, info["algorithms"], trajectories, sweep, notes, policy_notes)
