"""`uav-marl study status`: each trial's state, episodes and rate, read without touching the study."""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import shutil
import socket

import pandas as pd
import pytest
from test_study_archive import finish, started_study

from conftest import crash_after_first_checkpoint
from uav_marl.cli import main
from uav_marl.study.status import episode_rate, study_status
from uav_marl.train.runner import Trainer

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def files_state(path) -> dict:
    return {p: p.stat().st_mtime_ns for p in sorted(path.rglob("*"))}


def test_status_names_each_trials_state_and_the_time_left(tmp_path, monkeypatch, capsys):
    study, (first, second) = started_study(tmp_path / "study")
    finish(study, first)
    crash_after_first_checkpoint(monkeypatch, lambda: Trainer(second.config, study.trial_dir(second)).train())
    checkpoint = study.run(second).manifest()["progress"]["episodes"]
    budget = second.config.run.episodes
    before = files_state(study.path)
    assert main(["study", "status", str(study.path)]) == 0
    text = capsys.readouterr().out
    assert files_state(study.path) == before  # read-only
    assert "1 of 2 trials finished and evaluated" in text
    assert f"| ppo/seed_0 | finished and evaluated | {budget} / {budget} |" in text
    assert f"| ppo/seed_1 | stopped (`study resume` continues it); last checkpoint at {checkpoint} episodes |" in text
    assert "The rest: about" in text
    # A trial whose lock holder lives on this host is training now; a record older than the
    # process with its PID is another process's (the PID was reused).
    for started, state in ((datetime.datetime.now(datetime.UTC), "training now"),
                           (datetime.datetime(2000, 1, 1, tzinfo=datetime.UTC), "stopped")):
        study.run(second).lock_info_file.write_text(json.dumps(
            {"pid": os.getpid(), "host": socket.gethostname(), "started": started.isoformat(), "command": "test"}))
        assert f"| ppo/seed_1 | {state}" in study_status(study.path)
    # A trial copied in with --reuse names the study directory it was copied from.
    archive = tmp_path / "archive"
    study.write_engine(dataclasses.replace(study.read_engine(), reused={
        first.key: f"{archive / 'trials' / first.key}, copied there from {tmp_path / 'lost' / 'trials' / first.key}"}))
    copied = f"| ppo/seed_0 | finished and evaluated (copied in with --reuse from {archive}) |"
    assert copied in study_status(study.path)
    study.write_engine(dataclasses.replace(study.read_engine(), reused={first.key: "a, hand-edited note"}))
    assert "| ppo/seed_0 | finished and evaluated (copied in with --reuse from a, hand-edited note) |" in study_status(
        study.path)  # no run directory named: the text as it is
    # Not started: no run directory.
    shutil.rmtree(study.run(second).path)
    assert "| ppo/seed_1 | not started | 0 / " in study_status(study.path)
    # A run just starting: its train.csv created, its header not yet written.
    study.run(second).metrics_csv("train").parent.mkdir(parents=True)
    study.run(second).metrics_csv("train").touch()
    assert "| ppo/seed_1 | not started | 0 / " in study_status(study.path)


def test_episode_rate_is_over_the_last_window():
    rows = pd.DataFrame({"episode": [8, 16, 24, 32], "wall_seconds": [0.0, 1000.0, 2000.0, 4000.0]})
    assert episode_rate(rows, window=2500.0) == pytest.approx((32 - 16) / 3000 * 3600)
    assert episode_rate(rows, window=10_000.0) == pytest.approx((32 - 8) / 4000 * 3600)
    assert math.isnan(episode_rate(rows.iloc[:1]))
