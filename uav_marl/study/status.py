"""`uav-marl study status DIR`: where a study stands, trial by trial, and how long the rest takes.

Read-only: it takes no lock and writes nothing, so it is safe beside a running driver. A trial's
state comes from its run directory (manifest, final evaluation, the lock holder's record); its
episodes and rate from its train.csv as written so far (rows past the last checkpoint included:
a resume writes them again); the rest's duration from each arm's measured rate, at the last
driver's trials at a time. Rates are wall-clock, so they include whatever else ran beside.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from uav_marl.study.collect import evaluation_points
from uav_marl.study.reuse import copied_from_study
from uav_marl.study.spec import Trial
from uav_marl.study.studydir import EngineRecord, FinalEvalDir, StudyDir, trial_done
from uav_marl.tables import markdown_table
from uav_marl.train.rundir import RunDir

RATE_WINDOW_SECONDS = 1800.0
"""A running trial's rate is measured over its last half hour of training (or all of it, if shorter)."""


@dataclass(frozen=True)
class TrialStatus:
    """One trial's place: its state in words, episodes so far and its measured rate."""

    trial: Trial
    state: str
    episodes: int
    rate: float
    """Training episodes per wall-clock hour (nan: not measured)."""
    last_eval: str
    done: bool


def _train_rows(run: RunDir) -> pd.DataFrame | None:
    path = run.metrics_csv("train")
    if not path.is_file():
        return None
    try:
        rows = pd.read_csv(path, usecols=["episode", "wall_seconds"], on_bad_lines="skip").dropna()
    except pd.errors.EmptyDataError:  # created, its header not written yet (a run starting beside this read)
        return None
    return rows if len(rows) else None


def episode_rate(rows: pd.DataFrame, window: float = RATE_WINDOW_SECONDS) -> float:
    """Episodes per hour over the last `window` seconds of a train.csv's (episode, wall_seconds)
    rows; nan until two distinct wall-clock points exist (rows of one chunk share theirs)."""
    last = rows.iloc[-1]
    earlier = rows[rows["wall_seconds"] <= last["wall_seconds"] - window]
    start = earlier.iloc[-1] if len(earlier) else rows.iloc[0]
    seconds = last["wall_seconds"] - start["wall_seconds"]
    return (last["episode"] - start["episode"]) / seconds * 3600 if seconds > 0 else math.nan


def _last_eval(run: RunDir) -> str:
    """The last training evaluation's R_fair per scenario (the mean over its episodes)."""
    if not run.metrics_csv("eval").is_file():
        return "n/a"
    points = evaluation_points(run)
    if not len(points):
        return "n/a"
    last = points[points["episode"] == points["episode"].max()].set_index("scenario")["r_fair"]
    return " / ".join(f"{last[s]:.2f}" for s in sorted(last.index)) + f" at {int(points['episode'].max()):,}"


def trial_state(study: StudyDir, trial: Trial, engine: EngineRecord) -> str:
    """`trial`'s state in words, as `study status` and ARCHIVE.md say it (see the module)."""
    run = study.run(trial)
    if trial_done(run):
        copied = engine.reused.get(trial.key)
        if copied is None:
            return "finished and evaluated"
        return f"finished and evaluated (copied in with --reuse from {copied_from_study(copied)})"
    # The lock record first: a trial that has one needs no second read of its train.csv.
    if not run.path.is_dir() or (not run.lock_info_file.exists() and _train_rows(run) is None):
        return "not started"
    if run.is_run() and run.finished():
        return "trained; final evaluation not done (the next `study resume` or `study report` runs it)"
    if study.is_archive():
        return f"its curve so far, to {run.checkpoint_episodes():,} episodes (an archive keeps no checkpoint)"
    alive = run.holder_alive()
    where = ("training now" if alive else "training on another host (not checked)" if alive is None else
             "stopped (`study resume` continues it)")
    return f"{where}; last checkpoint at {run.checkpoint_episodes():,} episodes"


def trial_status(study: StudyDir, trial: Trial, engine: EngineRecord) -> TrialStatus:
    """Where `trial` of `study` stands (see the module)."""
    run = study.run(trial)
    rows = _train_rows(run) if run.path.is_dir() else None
    episodes = int(rows["episode"].iloc[-1]) if rows is not None else 0
    rate = episode_rate(rows) if rows is not None else math.nan
    done = trial_done(run)
    if done:
        info = FinalEvalDir.of(run).info()
        if info.get("wall_seconds"):
            rate = info["train_episodes"] / info["wall_seconds"] * 3600
    return TrialStatus(trial, trial_state(study, trial, engine), episodes, rate,
                       _last_eval(run) if run.path.is_dir() else "n/a", done)


def study_status(study_dir: str | os.PathLike) -> str:
    """The status of every trial of the study in `study_dir`, and an estimate of the rest, as text."""
    study = StudyDir(Path(study_dir)).check_study()
    engine = study.read_engine() if study.started() else EngineRecord()
    statuses = [trial_status(study, trial, engine) for trial in study.trials(engine, strict=False)]
    arm_rates = pd.DataFrame([{"arm": s.trial.arm, "rate": s.rate} for s in statuses]).dropna()
    arm_rate = arm_rates.groupby("arm")["rate"].median().to_dict()
    rows, core_hours, longest, unknown = [], 0.0, 0.0, []
    for status in statuses:
        budget = status.trial.config.run.episodes
        rate = status.rate if status.rate > 0 else arm_rate.get(status.trial.arm, math.nan)
        remaining = 0.0 if status.done else (budget - status.episodes) / rate if rate > 0 else math.nan
        if math.isnan(remaining):
            unknown.append(status.trial.key)
        else:
            core_hours, longest = core_hours + remaining, max(longest, remaining)
        rows.append({"trial": status.trial.key, "state": status.state,
                     "episodes": f"{status.episodes:,} / {budget:,}",
                     "episodes per hour": "n/a" if math.isnan(status.rate) else f"{status.rate:,.0f}",
                     "last training evaluation (eval-a / eval-b)": status.last_eval,
                     "hours left": "n/a" if math.isnan(remaining) else f"{remaining:.1f}"})
    done = sum(s.done for s in statuses)
    concurrency = (engine.recorded("max_concurrent") or [os.cpu_count() or 1])[-1]
    lines = [f"# Study `{study.spec().name}`: {done} of {len(statuses)} trials finished and evaluated", "",
             markdown_table(rows, list(rows[0]), formatter=str), ""]
    counted = len(statuses) - done - len(unknown)
    if counted:
        trials = "trial" if concurrency == 1 else "trials"
        wall = max(core_hours / concurrency, longest)  # no trial finishes sooner than its own time left
        lines.append(f"The rest: about {core_hours:.1f} trial-hours at the measured rates (a trial not started takes "
                     f"its arm's median rate), about {wall:.1f} h of wall-clock at {concurrency} {trials} at a time "
                     "(the last driver's).")
    if unknown:
        arms = sorted({key.split("/")[0] for key in unknown})
        lines.append(f"Not estimated: {len(unknown)} {'trial' if len(unknown) == 1 else 'trials'} of arms with no "
                     f"rate measured yet ({', '.join(arms)}).")
    return "\n".join(lines) + "\n"
