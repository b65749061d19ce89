"""The study report's report.md: `TEMPLATE` filled with the study's facts and tables.

The prose states no fact of its own: counts, budgets, concurrency, machines, thresholds and
targets all come from the study's data (`StudyData`, engine.json), the claims module or the
constants of the code that computed them.
"""

from __future__ import annotations

import itertools
import math
import os
import platform
import re
import string
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from uav_marl.config import EVAL_SCENARIOS
from uav_marl.evaluation import EVAL_SEED, SWEEP_APART
from uav_marl.evaluation_targets import TARGET_FRACTION
from uav_marl.provenance import cpu_model
from uav_marl.study import stats
from uav_marl.study.claims import TRAINING_REWARD_NOTE, paper_budget
from uav_marl.study.collect import (
    ARRIVED,
    ON_STATION,
    StudyData,
    aggregate,
    code_note,
    on_station_rule,
    pooled_reference,
)
from uav_marl.study.engine import CPUS_PER_TRIAL
from uav_marl.tables import markdown_table

TEMPLATE = string.Template("""\
# Study `$name`

$missing$trials Trials ran $machines; study wall-clock $wall_clock, $concurrency, $resources. Report written \
on $report_machine.

$notes

Final evaluation: each trial's final model, $episodes episodes per scenario on the fixed evaluation seed \
($seed), deterministic actions; a trial's score per scenario is its mean R_fair. Intervals are 95% \
stratified-bootstrap intervals (rliable, $reps replications) over seeds; IQM is the interquartile mean over \
(seed, scenario) scores.

Every R_fair is given twice: the episode average, and on station. On station: $on_station_rule.

## Budgets

$budget_text

$budgets

## Final R_fair

$final

Controllers on the same episodes (mean R_fair; deterministic, no seeds):

$references

![final scores](final_scores.png)

## Comparisons (probability of improvement, pooled final R_fair)

P(x > y) is the probability that a random seed of x scores above a random seed of y, averaged over \
eval-a and eval-b; the verdict names a winner only when its interval excludes 0.5.

$comparisons

## The paper's claims (Sec. V)

$claims

$unreachable

## Sample efficiency

![sample efficiency](sample_efficiency.png)

Every seed, so nothing hides behind the aggregate:

![per-seed curves](per_seed_curves.png)

$in_progress

## Time to target

Target: $target_fraction of hover_oracle's R_fair on both eval-a and eval-b at a training evaluation \
($targets). Not reached counts as infinite.

$time_to_target

![time to target](time_to_target.png)

## Wind resilience

R_fair of each final model minus hover_oracle's at the same mean wind speed (the wind-speed sweep), mean \
over seeds with its 95% interval$left_out; performance profiles normalise by hover_oracle per wind speed.

![wind resilience](wind_resilience.png)

![performance profile](performance_profile.png)

## Per seed

$per_seed

## The `paper` study (not run here)

`uav-marl study run paper` trains comparison's four arms at the paper's budget ($paper_budget). \
Estimated cost per trial on the machines the trials ran on (above), from the median rate over each arm's \
trials in this study, copied ones included ($concurrency, and \
whatever else ran beside them: alone, a trial runs faster), for the `paper` study's trial of each arm's \
algorithm and mode:

$cost

Launch it on a cluster: start Ray on every node (`ray start --head` on one, `ray start --address \
HEAD:6379` on the others), then on the head `uav-marl study run paper --out /shared/studies/paper \
--address HEAD:6379 --storage /shared/ray-results` (or an `s3://` / `gs://` URI); `--out` must be a path \
every node sees. Each trial takes $cpus_per_trial; `uav-marl study resume` continues it after an \
interruption.

Files: $files.
""")


def frame_table(frame: pd.DataFrame) -> str:
    """A DataFrame as a markdown table, its values as they print (cells here are preformatted)."""
    return markdown_table(frame.to_dict("records"), list(frame.columns), formatter=str)


def fmt(value: float, low: float | None = None, high: float | None = None, digits: int = 3) -> str:
    """A number to `digits` significant digits, with its interval if given; 'n/a' for nan."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    text = f"{value:.{digits}g}"
    return text if low is None else f"{text} [{low:.{digits}g}, {high:.{digits}g}]"


def machine_line() -> str:
    """CPU model and count of this machine (where the report is written)."""
    return f"{cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def _rounded(value: float) -> str:
    """A table cell to two decimals as pandas prints it rounded (-14.1 for -14.10); 'n/a' for nan."""
    return "n/a" if math.isnan(value) else str(round(float(value), 2))


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" + ("" if count == 1 else "s")


def concurrency_text(data: StudyData) -> str:
    """How many trials ran at once, from engine.json's drivers."""
    values = data.engine.recorded("max_concurrent")
    unrecorded = len(data.engine.experiments) - len(values)
    if not values:
        return "trials at once not recorded"
    changes = [value for value, _ in itertools.groupby(values)]  # successive drivers alike: said once
    notes = [] if len(changes) == 1 else [f"its {len(values)} drivers in turn"]
    if unrecorded:
        notes.append(f"{unrecorded} earlier {'driver' if unrecorded == 1 else 'drivers'} not recorded")
    text = (f"{_plural(changes[0], 'trial')} at a time" if len(changes) == 1 else
            f"{', then '.join(map(str, changes))} trials at a time")
    return text + (f" ({'; '.join(notes)})" if notes else "")


def resources_text(data: StudyData) -> str:
    """The CPUs (engine.json) and torch threads (the trials' configs) of each trial."""
    cpus = sorted(set(data.engine.recorded("cpus_per_trial")))
    threads = sorted({t.config.run.torch_threads for t in data.trials})
    cpu_text = " or ".join(map(str, cpus)) + (" CPU" if cpus == [1] else " CPUs") if cpus else "CPUs not recorded"
    return f"{cpu_text} and {' or '.join(map(str, threads))} torch thread{'' if threads == [1] else 's'} each"


def wall_clock_text(data: StudyData) -> str:
    """The study's wall-clock over the trials it trained itself; those copied in are timed where they trained."""
    (minutes, bounded), trained = data.wall_clock_minutes(), len(data.trained_here())
    copied = len(data.scores) // len(EVAL_SCENARIOS) - trained
    if not math.isfinite(minutes):
        return "not measured (every finished trial was copied in)"
    notes = [f"the {_plural(trained, 'trial')} trained here; the {copied} copied in with --reuse are timed where "
             "they trained, in the budgets table"] if copied else []
    if bounded:
        notes.append(f"at least: {bounded} evaluated before info.json recorded when, each taken to end after its "
                     "training and evaluation seconds")
    return f"{minutes:.0f} min" + (f" ({'; '.join(notes)})" if notes else "")


def machines_text(data: StudyData) -> str:
    """Where the trials ran: the drivers' machines (engine.json), or the cluster."""
    machines = list(dict.fromkeys(data.engine.recorded("machine")))
    where = "; then ".join(machines) if machines else "a machine not recorded"
    if data.engine.address:
        return f"on the Ray cluster at {data.engine.address} (driver: {where})"
    return f"on {where}"


def unrecorded_note(data: StudyData) -> str:
    """A line for a study whose engine.json predates the record of its drivers, or that trained nothing itself."""
    if data.engine.drivers:
        return ""
    if data.reused and not data.trained_here():
        return ("No driver of this study has trained a trial: each finished one was copied in with `--reuse` "
                "(below), and where, and how many at once, it ran is its own study's record.")
    return ("The study started before engine.json recorded its drivers, so where its trials ran, how many at once "
            "and with how many CPUs is not known; the wall-clock figures below are as measured there.")


def budget_text(data: StudyData, budgets: pd.DataFrame) -> str:
    """What the budgets table shows: equal or different episodes and updates per episode."""
    episodes = sorted({data.arm_config(arm).run.episodes for arm in data.arms})
    ratios = budgets["updates_per_episode"].to_numpy(dtype=float)
    parts = [f"Every arm trains {episodes[0]:,} episodes." if len(episodes) == 1 else
             f"The arms train different budgets ({', '.join(f'{e:,}' for e in episodes)} episodes)."]
    parts.append(f"Gradient updates per episode are equal too ({ratios[0]:.1f})." if np.allclose(ratios, ratios[0])
                 else "Gradient updates per episode differ across arms (the table's `updates_per_episode`).")
    if len({data.arm_config(arm).run.mode for arm in data.arms}) > 1:
        parts.append("A shared policy sees one transition per UAV, so matching updates per episode takes a smaller "
                     "update-to-data ratio (and a larger PPO minibatch) in the shared arms.")
    parts.append(f"Wall-clock is what each trial spent, on a machine running {concurrency_text(data)} (and any "
                 "other work).")
    return " ".join(parts)


def budgets_table(data: StudyData) -> pd.DataFrame:
    budgets = data.budgets.groupby("arm", sort=False).agg(
        seeds=("seed", "count"), episodes=("episodes", "median"), env_steps=("env_steps", "median"),
        gradient_updates=("gradient_steps", "median"), minutes_median=("wall_seconds", lambda s: s.median() / 60),
        minutes_min=("wall_seconds", lambda s: s.min() / 60), minutes_max=("wall_seconds", lambda s: s.max() / 60))
    budgets["updates_per_episode"] = budgets["gradient_updates"] / budgets["episodes"]
    return budgets.loc[data.arms].reset_index()


def _budget_cells(budgets: pd.DataFrame) -> pd.DataFrame:
    cells = budgets.copy()
    for column in ("minutes_median", "minutes_min", "minutes_max", "updates_per_episode"):
        cells[column] = cells[column].map(lambda v: f"{v:.1f}")
    for column in ("episodes", "env_steps", "gradient_updates"):
        cells[column] = cells[column].map(lambda v: f"{v:.0f}")
    return cells.rename(columns={"env_steps": "transitions"})


def final_table(data: StudyData, aggregates: pd.DataFrame) -> pd.DataFrame:
    """Per arm: IQM of the episode average per scenario group, its mean pooled, and the on-station
    IQM pooled with the seeds on station in every scenario and the episodes on station."""
    rows = []
    for arm in data.arms:
        cells = {f"IQM {group}": fmt(*(aggregate(aggregates, arm, "r_fair", group)[k]
                                        for k in ("iqm", "iqm_low", "iqm_high")))
                 for group in ("eval-a", "eval-b", "pooled")}
        pooled = aggregate(aggregates, arm)
        on = aggregate(aggregates, arm, ON_STATION)
        scores = data.scores[data.scores["arm"] == arm]
        rows.append({"arm": arm, "seeds": data.seeds_of(arm), **cells,
                     "mean pooled": fmt(pooled["mean"], pooled["mean_low"], pooled["mean_high"]),
                     "IQM on station, pooled": fmt(on["iqm"], on["iqm_low"], on["iqm_high"]),
                     "seeds on station": f"{int(on['seeds'])}/{data.seeds_of(arm)}",
                     "episodes on station": f"{int(scores[ARRIVED].sum())}/{int(scores['episodes'].sum())}"})
    return pd.DataFrame(rows)


def references_table(references: pd.DataFrame) -> pd.DataFrame:
    """Per controller: the episode average per scenario and pooled, the same on station, and the
    episodes on station."""
    rows = []
    for policy, group in references.groupby("policy", sort=True):
        by = group.set_index("scenario")
        row: dict[str, str] = {"policy": policy}
        for metric, label in (("r_fair", ""), (ON_STATION, " on station")):
            row |= {f"{s}{label}": _rounded(by.loc[s, metric]) for s in EVAL_SCENARIOS}
            row[f"pooled{label}"] = _rounded(pooled_reference(references, policy, metric))
        row["episodes on station"] = f"{int(group[ARRIVED].sum())}/{int(group['episodes'].sum())}"
        rows.append(row)
    return pd.DataFrame(rows)


def per_seed_table(data: StudyData, ttt: pd.DataFrame) -> pd.DataFrame:
    table = data.scores.pivot_table(index=["arm", "seed"], columns="scenario", values="r_fair").round(2)
    on = data.scores.pivot_table(index=["arm", "seed"], columns="scenario", values=ON_STATION, dropna=False)
    on = on.reindex(columns=list(EVAL_SCENARIOS)).map(_rounded)
    table = table.join(on.rename(columns={s: f"{s} on station" for s in EVAL_SCENARIOS}))
    return table.join(ttt.set_index(["arm", "seed"])[["episodes", "minutes"]].rename(
        columns={"episodes": "episodes to target", "minutes": "minutes to target"}).round(1)).reset_index()


IN_PROGRESS_FIGURE = "in_progress_curves.png"
IN_PROGRESS_CSV = "curves_in_progress.csv"


def in_progress_table(data: StudyData) -> pd.DataFrame:
    """Per trial still training: its last training evaluation (the mean over its evaluation
    episodes per scenario) and each finished arm's IQM over its seeds at the same episode."""
    finished = data.curves.groupby(["arm", "episode", "scenario"])["r_fair"].apply(stats.iqm)
    rows = []
    for (arm, seed), group in data.in_progress.groupby(["arm", "seed"], sort=False):
        last = group[group["episode"] == group["episode"].max()].set_index("scenario")["r_fair"]
        episode = int(group["episode"].max())
        row = {"trial": f"{arm}/seed_{seed}", "episodes so far": f"{episode:,}",
               **{s: _rounded(last.get(s, math.nan)) for s in EVAL_SCENARIOS}}
        for other in data.arms:
            values = [finished.get((other, episode, s), math.nan) for s in EVAL_SCENARIOS]
            row[f"{other} (IQM) at the same episode"] = " / ".join(map(_rounded, values))
        rows.append(row)
    return pd.DataFrame(rows)


def in_progress_text(data: StudyData, episodes: int) -> str:
    """The report's section on the trials still training ("" when there are none)."""
    if not len(data.in_progress):
        return ""
    arms = list(dict.fromkeys(data.in_progress["arm"]))
    eval_episodes = sorted({data.arm_config(arm).run.eval_episodes for arm in arms})
    trials = data.in_progress.groupby(["arm", "seed"]).ngroups
    return (f"## Trials still training\n\n{_plural(trials, 'trial')} had not finished when this report was "
            f"written. Their training evaluations so far, as of each one's last checkpoint "
            f"({' or '.join(map(str, eval_episodes))} episodes per scenario at each point, deterministic actions; "
            f"the final evaluation takes {episodes}), eval-a / eval-b beside each finished arm's IQM over its seeds "
            f"at the same episode. They are in no aggregate above; `{IN_PROGRESS_CSV}` has every point.\n\n"
            f"{frame_table(in_progress_table(data))}\n\n![trials still training]({IN_PROGRESS_FIGURE})")


def render(data: StudyData, *, aggregates: pd.DataFrame, pairs: pd.DataFrame, ttt: pd.DataFrame,
           claims: pd.DataFrame, unreachable: str, references: pd.DataFrame, targets: Mapping[str, float],
           cost: pd.DataFrame, episodes: int, files: Sequence[str]) -> str:
    """report.md's text."""
    spec = data.spec
    budgets = budgets_table(data)
    go_on = (f"This is an archive of the finished ones (`{data.study.ARCHIVE}`): train the rest with "
             f"`{data.study.rest_of_archive_command()}`" if data.study.is_archive() else
             f"Continue with `uav-marl study resume {data.study}`")
    missing = (f"**Missing: {_plural(len(data.missing), 'trial')} {'has' if len(data.missing) == 1 else 'have'} "
               f"not finished** ({', '.join(data.missing)}); every "
               f"number below leaves them out. {go_on}.\n\n" if data.missing else "")
    trials = (f"{len(data.scores) // len(EVAL_SCENARIOS)} finished trials: arms {', '.join(data.arms)} x seeds "
              f"{', '.join(map(str, sorted(data.scores['seed'].unique())))} (the spec's seeds: "
              f"{', '.join(map(str, spec.seeds))}) on the `{spec.train_preset}` training preset, with the configs the "
              "engine resolved when the study started (engine.json; each trial's `config.yaml`).")
    reuse_note = (f"Copied from another study with `--reuse`, or from this study's archive on another machine "
                  f"(each trained by the last study it names, so its wall-clock is that study's, under its load): "
                  f"{', '.join(f'{t} (from {src})' for t, src in data.reused.items())}."
                  if data.reused else "")
    notes = "\n\n".join(n for n in (unrecorded_note(data), reuse_note, code_note(data.code) if data.code else "")
                        if n)
    pair_cells = pairs.assign(**{"P(x > y)": [fmt(r.p_x_better, r.low, r.high, 2) for r in pairs.itertuples()]})[
        ["x", "y", "P(x > y)", "verdict"]] if len(pairs) else pairs
    ttt_summary = ttt.groupby("arm", sort=False).agg(
        reached=("reached", lambda s: f"{int(s.sum())}/{len(s)}"),
        median_episodes=("episodes", "median"), median_minutes=("minutes", "median")).reset_index().round(1)
    claims_block = (frame_table(claims[["mode", "claim", "measurement", "verdict"]]) + "\n\n" + TRAINING_REWARD_NOTE
                    + f" A verdict needs at least {stats.MIN_SEEDS} seeds per arm." if len(claims) else
                    "Not judged here: the claims compare TD3 with PPO (or centralized with parameter-shared), and "
                    "this study has no such pair of arms.")
    left_out = (f" ({', '.join(SWEEP_APART)}, far below the rest, is left out of the figure; "
                "`sweep.csv` has it)")
    text = TEMPLATE.substitute(
        name=spec.name, missing=missing, trials=trials, machines=machines_text(data),
        wall_clock=wall_clock_text(data), concurrency=concurrency_text(data),
        resources=resources_text(data), report_machine=machine_line(), notes=notes, episodes=episodes,
        seed=EVAL_SEED, reps=stats.REPS, on_station_rule=on_station_rule(data.arm_config(data.arms[0]).env),
        budget_text=budget_text(data, budgets), budgets=frame_table(_budget_cells(budgets)),
        final=frame_table(final_table(data, aggregates)), references=frame_table(references_table(references)),
        comparisons=frame_table(pair_cells) if len(pairs) else "(no compare pairs)", claims=claims_block,
        unreachable=unreachable, target_fraction=f"{TARGET_FRACTION:.0%}",
        targets=" / ".join(f"{targets[s]:.2f}" for s in EVAL_SCENARIOS), time_to_target=frame_table(ttt_summary),
        left_out=left_out, in_progress=in_progress_text(data, episodes),
        per_seed=frame_table(per_seed_table(data, ttt)), paper_budget=paper_budget(),
        cost=frame_table(cost), cpus_per_trial=_plural(CPUS_PER_TRIAL, "CPU"),
        files=", ".join(f"`{name}`" for name in files))
    return re.sub(r"\n{3,}", "\n\n", text)
