"""`uav-marl study report`: a study's answer, with intervals, in ``DIR/report/``.

Writes ``scores.csv`` (one row per trial and evaluation scenario: the final evaluation, episode
average and on-station R_fair), ``curves.csv`` (every trial's evaluation points), ``sweep.csv``
(final models and the controllers against the mean wind speed), ``budgets.csv``,
``time_to_target.csv``, ``aggregates.csv``, ``comparisons.csv``, ``claims.csv``,
``performance_profiles.csv``, the PNG figures, ``report.md`` and ``report.json``. Unfinished
trials are listed as missing and left out of every aggregate; those still training are shown
apart, their curves so far (``curves_in_progress.csv``, ``in_progress_curves.png``).

In parts: `collect` gathers the data (and runs the final evaluations), `claims` judges the
paper's claims, `figures` draws, `markdown` fills report.md's template; this module writes them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from uav_marl.config import EVAL_SCENARIOS, atomic_write_text, config_to_dict
from uav_marl.evaluation_dir import write_frame
from uav_marl.evaluation_targets import hover_targets
from uav_marl.report import save_figure
from uav_marl.study import figures
from uav_marl.study.claims import paper_claims, paper_cost_estimate, unreachable_note
from uav_marl.study.collect import aggregate_table, collect, comparisons, reference_scores, time_to_target
from uav_marl.study.final_eval import FINAL_EPISODES
from uav_marl.study.markdown import IN_PROGRESS_CSV, IN_PROGRESS_FIGURE, machine_line, render

TABLES = ("scores", "curves", "sweep", "budgets", "time_to_target", "aggregates", "comparisons", "claims",
          "performance_profiles")
"""The CSV files of a report (``<name>.csv``)."""


def write_study_report(study_dir: str | os.PathLike, episodes: int = FINAL_EPISODES, progress: bool = True) -> Path:
    """Write ``DIR/report/`` (tables, CSVs, figures, report.md); returns the report.md path."""
    data = collect(study_dir, episodes, progress)
    out = data.study.report_dir
    out.mkdir(exist_ok=True)
    config = data.arm_config(data.arms[0])
    references, reference_sweep = reference_scores(config.env, episodes)
    targets = hover_targets(config.env, config.run.eval_episodes)
    aggregates = aggregate_table(data)
    pairs = comparisons(data)
    ttt = time_to_target(data.curves, np.array([targets[s] for s in EVAL_SCENARIOS]))
    claims = paper_claims(data, ttt, aggregates, references)
    profile_figure, profiles = figures.performance_profile_figure(data, reference_sweep)
    tables = {"scores": data.scores, "curves": data.curves,
              "sweep": pd.concat([data.sweep, reference_sweep.rename(columns={"policy": "arm"})], ignore_index=True),
              "budgets": data.budgets, "time_to_target": ttt, "aggregates": aggregates, "comparisons": pairs,
              "claims": claims, "performance_profiles": profiles}
    for name in TABLES:
        write_frame(tables[name], out / f"{name}.csv")
    save_figure(figures.final_scores_figure(aggregates, references), out / "final_scores.png")
    save_figure(figures.sample_efficiency_figure(data), out / "sample_efficiency.png")
    save_figure(figures.per_seed_figure(data), out / "per_seed_curves.png")
    save_figure(figures.wind_resilience_figure(data, reference_sweep), out / "wind_resilience.png")
    save_figure(profile_figure, out / "performance_profile.png")
    save_figure(figures.time_to_target_figure(ttt, data.arms, config.run.episodes), out / "time_to_target.png")
    files = [f"{name}.csv" for name in TABLES]
    if len(data.in_progress):
        write_frame(data.in_progress, out / IN_PROGRESS_CSV)
        save_figure(figures.in_progress_figure(data), out / IN_PROGRESS_FIGURE)
        files.append(IN_PROGRESS_CSV)
    else:  # an earlier report's, of trials that have finished since
        for name in (IN_PROGRESS_CSV, IN_PROGRESS_FIGURE):
            (out / name).unlink(missing_ok=True)
    report = out / "report.md"
    atomic_write_text(report, render(
        data, aggregates=aggregates, pairs=pairs, ttt=ttt, claims=claims,
        unreachable=unreachable_note(data, aggregates, references), references=references, targets=targets,
        cost=paper_cost_estimate(data), episodes=episodes, files=files))
    atomic_write_text(out / "report.json", json.dumps(
        {"study": data.spec.to_dict(), "episodes": episodes, "missing": data.missing, "machine": machine_line(),
         "env": config_to_dict(config.env)}, indent=2, default=str) + "\n")
    return report
