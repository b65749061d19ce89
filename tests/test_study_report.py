"""The study report in parts on hand-made data (no training, no Ray): the paper's "near 22" judged
on the on-station R_fair against hover_oracle's, what no policy reaches said plainly, and
report.md's facts taken from the study (its drivers' concurrency and machine), not from the
machine the report is written on."""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import types
import warnings

import numpy as np
import pandas as pd
import pytest

from uav_marl.config import EVAL_SCENARIOS
from uav_marl.study import stats
from uav_marl.study.claims import PAPER, on_station_targets, paper_claims, paper_cost_estimate, unreachable_note
from uav_marl.study.collect import (
    ARRIVED,
    ON_STATION,
    StudyData,
    aggregate,
    aggregate_table,
    comparisons,
    episode_means,
    time_to_target,
)
from uav_marl.study.figures import final_scores_figure
from uav_marl.study.final_eval import final_evaluation
from uav_marl.study.markdown import concurrency_text, render, unrecorded_note, wall_clock_text
from uav_marl.study.spec import load_spec, spec_from_dict
from uav_marl.study.studydir import EngineRecord, FinalEvalDir, StudyDir
from uav_marl.train.config import make_train_config
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer

SEEDS = (0, 1, 2, 3, 4)
SPEC = {"name": "paperish", "train_preset": "smoke", "seeds": list(SEEDS),
        "arms": {"td3": {"run": {"algo": "td3"}}, "ppo": {"run": {"algo": "ppo"}}}, "compare": [["td3", "ppo"]]}
DRIVERS = EngineRecord().with_driver("paperish-1", 3, 1, "Test CPU, 8 cores")


def study_data(tmp_path, on_station: dict[str, float | None], average: dict[str, float]) -> StudyData:
    """Five seeds per arm whose final R_fair (episode average, and on station; None: never on
    station) scatter by +-0.2 around the given values; curves, budgets and training tails to match."""
    spec = spec_from_dict(SPEC)
    scores, curves, sweep, budgets, tails = [], [], [], [], []
    for arm in spec.arms:
        for k, seed in enumerate(SEEDS):
            jitter = 0.1 * (k - 2)
            for scenario in EVAL_SCENARIOS:
                on = on_station[arm]
                scores.append({"arm": arm, "seed": seed, "scenario": scenario, "episodes": 10,
                               "r_fair": average[arm] + jitter, ON_STATION: math.nan if on is None else on + jitter,
                               ARRIVED: 0 if on is None else 10})
                curves += [{"arm": arm, "seed": seed, "episode": e, "env_steps": 256 * e, "wall_seconds": 6.0 * e,
                            "scenario": scenario, "r_fair": average[arm] * e / 20 + jitter, "reward": 0.5}
                           for e in (10, 20)]
            sweep += [{"arm": arm, "seed": seed, "wind_speed": w, "r_fair": average[arm] - w / 4} for w in (0.0, 6.0)]
            budgets.append({"arm": arm, "seed": seed, "episodes": 20, "env_steps": 5120, "gradient_steps": 1280,
                            "wall_seconds": 120.0})
            tails.append({"arm": arm, "seed": seed, "train_reward": 0.6 + jitter, "train_reward_std": 0.1,
                           "train_r_fair": average[arm]})
    return StudyData(spec, StudyDir(tmp_path), DRIVERS, spec.trials(), pd.DataFrame(scores), pd.DataFrame(curves),
                     pd.DataFrame(sweep), pd.DataFrame(budgets), pd.DataFrame(tails), code={"td3/seed_0": "abc"})


def references(hover_on_station: float | None) -> pd.DataFrame:
    """The controllers as `reference_scores` gives them: hover_oracle and position_oracle average
    about 18 from the evaluation starts; hover_oracle holds `hover_on_station` once on station."""
    rows = []
    for policy, average, on in (("hover_oracle", 18.4, hover_on_station), ("position_oracle", 18.3, 21.0),
                                ("static", -30.0, None)):
        rows += [{"policy": policy, "scenario": s, "episodes": 10, "reward": 0.5, "r_fair": average,
                  ON_STATION: math.nan if on is None else on, ARRIVED: 0 if on is None else 10}
                 for s in EVAL_SCENARIOS]
    return pd.DataFrame(rows)


@pytest.fixture(autouse=True)
def few_bootstrap_replications(monkeypatch):
    """The intervals here only need to be narrow around the hand-made scores."""
    monkeypatch.setattr(stats, "REPS", 200)


def near_row(claims: pd.DataFrame) -> dict:
    return claims[claims["claim"].str.startswith("TD3 evaluates near")].iloc[0].to_dict()


def test_episode_means_count_the_episodes_on_station():
    frame = pd.DataFrame({"scenario": ["eval-a"] * 3, "episode": [0, 1, 2], "wind": "paper",
                          "r_fair": [10.0, 14.0, 18.0], ON_STATION: [np.nan, 20.0, 22.0],
                          "arrival_step": [np.nan, 40.0, 60.0]})
    means = episode_means(frame, ["scenario"]).iloc[0]
    assert (means["episodes"], means[ARRIVED]) == (3, 2)
    assert means["r_fair"] == 14.0 and means[ON_STATION] == 21.0 and means["arrival_step"] == 50.0


def test_td3_near_22_is_judged_on_station_against_hover_oracle(tmp_path):
    """TD3 at hover_oracle's on-station R_fair and PPO 6 below it hold the paper's claim, although
    both average far below 22 over the episode (as every policy does here)."""
    hover_on = 22.3
    td3_target, ppo_target = on_station_targets(hover_on)
    assert (td3_target, ppo_target) == (hover_on, hover_on - (PAPER["td3_r_fair"] - PAPER["ppo_r_fair"]))
    data = study_data(tmp_path, on_station={"td3": td3_target, "ppo": ppo_target},
                      average={"td3": 18.0, "ppo": 14.0})
    refs = references(hover_on)
    aggregates = aggregate_table(data)
    assert set(aggregates["metric"]) == {"r_fair", ON_STATION}
    assert aggregate(aggregates, "td3", ON_STATION)["iqm"] == pytest.approx(td3_target)
    assert aggregate(aggregates, "td3")["iqm"] == pytest.approx(18.0)
    ttt = time_to_target(data.curves, np.array([17.0, 17.0]))
    claims = paper_claims(data, ttt, aggregates, refs)
    row = near_row(claims)
    assert row["verdict"] == "holds", row
    assert "on-station R_fair TD3 22.3" in row["measurement"] and "episode averages: TD3 18" in row["measurement"]
    note = unreachable_note(data, aggregates, refs)
    assert note.startswith("No policy here, learned or hand-made, reaches the paper's 22 as an episode average")
    assert "hover_oracle's 18.4" in note and "hover_oracle holds 22.3 once on station" in note

    # TD3 on station two below hovering: the claim does not hold, whatever its episode average.
    short = study_data(tmp_path, on_station={"td3": hover_on - 2, "ppo": ppo_target},
                       average={"td3": 18.0, "ppo": 14.0})
    short_claims = paper_claims(short, ttt, aggregate_table(short), refs)
    assert near_row(short_claims)["verdict"] == "does not hold"
    # A TD3 that never comes on station does not hold it either; said so.
    never = study_data(tmp_path, on_station={"td3": None, "ppo": ppo_target}, average={"td3": 18.0, "ppo": 14.0})
    never_aggregates = aggregate_table(never)
    assert aggregate(never_aggregates, "td3", ON_STATION)["seeds"] == 0
    never_row = near_row(paper_claims(never, ttt, never_aggregates, refs))
    assert never_row["verdict"] == "does not hold" and "never on station" in never_row["measurement"]
    # Where hover_oracle itself never comes on station (too short episodes), nothing is judged.
    unjudged = near_row(paper_claims(data, ttt, aggregates, references(None)))
    assert unjudged["verdict"] == "not judged (hover_oracle never on station)"


def test_report_md_states_the_studys_facts_not_the_report_machines(tmp_path):
    data = study_data(tmp_path, on_station={"td3": 22.3, "ppo": 16.3}, average={"td3": 18.0, "ppo": 14.0})
    refs = references(22.3)
    aggregates = aggregate_table(data)
    ttt = time_to_target(data.curves, np.array([17.0, 17.0]))
    claims = paper_claims(data, ttt, aggregates, refs)
    text = render(data, aggregates=aggregates, pairs=comparisons(data), ttt=ttt, claims=claims,
                  unreachable=unreachable_note(data, aggregates, refs), references=refs,
                  targets={"eval-a": 17.0, "eval-b": 17.0}, cost=pd.DataFrame([{"arm": "td3"}]),
                  episodes=10, files=["scores.csv"])
    assert "Trials ran on Test CPU, 8 cores" in text and "3 trials at a time, 1 CPU and 1 torch thread each" in text
    assert "two trials at a time" not in text and "$" not in text
    assert "within the hotspot's radius (50 m" in text  # the on-station rule, with the study's radius
    assert "| td3 | 5 |" in text and "| 22.3 [" in text  # the on-station IQM beside the episode average
    assert "| hover_oracle | 18.4 | 18.4 | 18.4 | 22.3 | 22.3 | 22.3 | 20/20 |" in text
    assert "Every arm trains 960 episodes" not in text and "Every arm trains 4 episodes" in text


def test_concurrency_is_each_drivers(tmp_path):
    data = study_data(tmp_path, on_station={"td3": 22.0, "ppo": 16.0}, average={"td3": 18.0, "ppo": 14.0})
    assert concurrency_text(data) == "3 trials at a time"
    data.engine = DRIVERS.with_driver("paperish-2", 1, 1, "Test CPU, 8 cores")
    assert concurrency_text(data) == "3, then 1 trials at a time (its 2 drivers in turn)"
    data.engine = data.engine.with_driver("paperish-3", 1, 1, "Test CPU, 8 cores")
    assert concurrency_text(data) == "3, then 1 trials at a time (its 3 drivers in turn)"
    data.engine = data.engine.with_driver("paperish-4", 3, 1, "Test CPU, 8 cores")
    assert concurrency_text(data) == "3, then 1, then 3 trials at a time (its 4 drivers in turn)"
    data.engine = EngineRecord(experiments=("old",)).with_driver("new", 2, 1, "Test CPU, 8 cores")
    assert concurrency_text(data) == "2 trials at a time (1 earlier driver not recorded)"
    data.engine = EngineRecord(experiments=("old",))
    assert concurrency_text(data) == "trials at once not recorded"


def test_the_study_wall_clock_is_the_trials_trained_here_from_their_recorded_times(tmp_path):
    """From the first creation to the last `evaluated_at` over the trials not copied in (no file
    mtime: a checkout resets it); a final evaluation older than `evaluated_at` gives a lower bound."""
    data = study_data(tmp_path, on_station={"td3": 22.0, "ppo": 16.0}, average={"td3": 18.0, "ppo": 14.0})
    start = datetime.datetime(2026, 12, 24, 15, 0, tzinfo=datetime.UTC)
    for k, trial in enumerate(data.trials):
        run = data.study.run(trial)
        run.path.mkdir(parents=True)
        run.manifest_file.write_text(json.dumps({"created": (start + datetime.timedelta(minutes=k)).isoformat(),
                                                 "finished": True}))
        final = FinalEvalDir.of(run)
        final.path.mkdir()
        final.info_file.write_text(json.dumps({"wall_seconds": 600.0, "evaluation_seconds": 60.0, "evaluated_at": (
            start + datetime.timedelta(minutes=k + 30)).isoformat()}))
    last = len(data.trials) - 1
    assert data.wall_clock_minutes() == (last + 30, 0)
    assert wall_clock_text(data) == f"{last + 30} min"
    # Copied trials are left out, and said to be timed where they trained.
    data.engine = dataclasses.replace(data.engine, reused={t.key: "elsewhere" for t in data.trials[1:]})
    assert data.wall_clock_minutes() == (30, 0)
    assert wall_clock_text(data).startswith(f"30 min (the 1 trial trained here; the {last} copied in with --reuse")
    # An evaluation that predates evaluated_at ends at creation + training + evaluation seconds.
    final = FinalEvalDir.of(data.study.run(data.trials[0]))
    final.info_file.write_text(json.dumps({"wall_seconds": 600.0, "evaluation_seconds": 60.0}))
    assert data.wall_clock_minutes() == (11, 1)
    assert "at least: 1 evaluated before info.json recorded when" in wall_clock_text(data)
    # A study that copied every trial and trained none has no drivers: said as such, not as an old record.
    data.engine = EngineRecord(reused={t.key: "elsewhere" for t in data.trials})
    assert unrecorded_note(data).startswith("No driver of this study has trained a trial")
    assert wall_clock_text(data) == "not measured (every finished trial was copied in)"
    assert unrecorded_note(dataclasses.replace(data, engine=EngineRecord())).startswith("The study started before")


def test_a_final_evaluation_cached_without_on_station_figures_is_redone(tmp_path):
    """A trial evaluated before episodes carried the on-station metrics gets them at its next
    report: the cache is recomputed, to the same numbers (the evaluation is deterministic)."""
    run = RunDir(Trainer(make_train_config("smoke"), tmp_path / "run").train())
    info = final_evaluation(run.path, episodes=1, sweep_episodes=1)
    final = FinalEvalDir.of(run)
    episodes = pd.read_csv(final.episodes_file)
    assert {ON_STATION, "arrival_step"} <= set(episodes.columns)
    final.episodes_file.write_text(episodes.drop(columns=[ON_STATION, "arrival_step"]).to_csv(index=False))
    again = final_evaluation(run.path, episodes=1, sweep_episodes=1)
    pd.testing.assert_frame_equal(pd.read_csv(final.episodes_file), episodes)
    timing = ("evaluation_seconds", "evaluated_at")
    assert {k: v for k, v in again.items() if k not in timing} == {k: v for k, v in info.items() if k not in timing}
    assert datetime.datetime.fromisoformat(again["evaluated_at"]).tzinfo is not None
    assert final_evaluation(run.path, episodes=1, sweep_episodes=1) == again  # now it is the cache


def test_the_final_scores_figure_of_a_single_arm_draws_without_warnings():
    # One arm makes one-row Series; matplotlib deprecates float() of those (a FutureWarning per bar).
    aggregates = pd.DataFrame([{"metric": metric, "arm": "ppo_centralized", "scenarios": group, "seeds": 1,
                                "iqm": 19.0, "iqm_low": 18.5, "iqm_high": 19.5}
                               for metric in ("r_fair", "r_fair_on_station")
                               for group in ("eval-a", "eval-b", "pooled")])
    references = pd.DataFrame([{"policy": "hover_oracle", "scenario": s, "r_fair": 19.2, "r_fair_on_station": 22.0}
                               for s in ("eval-a", "eval-b")])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figure = final_scores_figure(aggregates, references)
    assert len(figure.axes) == 3


def test_the_paper_cost_prices_an_arm_as_the_paper_studys_trial_of_its_algorithm_and_mode():
    # The long study's TD3 makes 0.25 updates per transition; the `paper` study's, one. An algorithm
    # the `paper` study has no arm of takes the `paper` preset.
    configs = {"td3_long": load_spec("long_centralized").arm_config("td3_centralized", 0),
               "mappo": make_train_config("quick", run__algo="mappo", run__mode="shared")}
    data = types.SimpleNamespace(arms=list(configs), arm_config=configs.__getitem__, budgets=pd.DataFrame(
        {"arm": list(configs), "gradient_steps": [360_000.0, 0.0], "env_steps": [0.0, 3_600_000.0],
         "wall_seconds": [3600.0, 3600.0]}))
    cost = paper_cost_estimate(data).set_index("arm")
    paper = make_train_config("paper")
    transitions = paper.run.episodes * paper.env.episode.max_steps
    assert configs["td3_long"].algorithm.cost_basis(configs["td3_long"]).planned == 0.25 * 10_000 * 256
    assert cost.loc["td3_long", "estimated hours per trial"] == f"{transitions / 100 / 3600:.1f}"
    assert cost.loc["td3_long", "basis"].endswith("(the `paper` study's td3_centralized)")
    n_uavs = paper.env.n_uavs  # MAPPO's env steps are per agent
    assert cost.loc["mappo", "estimated hours per trial"] == f"{transitions * n_uavs / 1000 / 3600:.1f}"
    assert cost.loc["mappo", "basis"].endswith("(the `paper` preset)")
