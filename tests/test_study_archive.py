"""`uav-marl study archive`: a study's finished trials, without checkpoints, that another study reuses, and the
curves so far of those still training."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import yaml

from conftest import crash_after_first_checkpoint
from uav_marl.cli import main
from uav_marl.config import ConfigError
from uav_marl.study.archive import archive_study, archived_paths, curve_paths
from uav_marl.study.engine import finished_trials_by_config, resume_study, reuse_trials, run_study
from uav_marl.study.final_eval import final_evaluation
from uav_marl.study.report import write_study_report
from uav_marl.study.spec import spec_from_dict
from uav_marl.study.studydir import EngineRecord, StudyDir
from uav_marl.train.config import training_digest
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

SPEC = {"name": "tiny_archive", "train_preset": "smoke", "seeds": [0, 1], "arms": {"ppo": {"run": {"algo": "ppo"}}},
        "compare": []}


def started_study(path) -> tuple[StudyDir, list]:
    """A study directory as the engine starts one (spec and engine.json), with no trial trained."""
    study, spec = StudyDir(path), spec_from_dict(SPEC)
    path.mkdir()
    study.write_spec(spec)
    trials = spec.trials()
    study.write_engine(EngineRecord(trial_configs=StudyDir.trial_configs(trials)))
    return study, trials


def finish(study: StudyDir, trial) -> RunDir:
    """Train `trial` to the end and run its final evaluation, as a study's trial does."""
    Trainer(trial.config, study.trial_dir(trial)).train()
    final_evaluation(study.trial_dir(trial), episodes=2)
    return study.run(trial)


def test_an_archive_keeps_finished_trials_without_checkpoints_and_another_study_reuses_them(tmp_path, monkeypatch,
                                                                                             capsys):
    study, (first, second) = started_study(tmp_path / "study")
    done = finish(study, first)
    crash_after_first_checkpoint(monkeypatch, lambda: Trainer(second.config, study.trial_dir(second)).train())
    assert main(["study", "archive", str(study.path), str(tmp_path / "archive")]) == 0
    archive = StudyDir(tmp_path / "archive")

    # The finished, evaluated trial with exactly the files its results need, byte for byte; of the
    # one still training, its curve so far.
    kept, curve = archive.run(first), archive.run(second)
    assert archive.run_dirs() == [kept.path, curve.path]
    assert sorted(p.name for p in kept.path.iterdir()) == sorted(p.name for p in archived_paths(done))
    training = study.run(second)
    assert sorted(p.name for p in curve.path.iterdir()) == sorted(p.name for p in curve_paths(training))
    for run, copy, paths in ((done, kept, (done.final_model, done.final_eval_dir / "info.json")),
                             (training, curve, ())):
        for path in (run.manifest_file, run.train_csv, run.eval_csv, *paths):
            assert (copy.path / path.relative_to(run.path)).read_bytes() == path.read_bytes()
    assert yaml.safe_load(archive.spec_file.read_text()) == yaml.safe_load(study.spec_file.read_text())
    assert archive.read_engine() == study.read_engine()
    listing = (archive.path / "ARCHIVE.md").read_text()
    stopped_at = training.manifest()["progress"]["episodes"]
    assert "| ppo/seed_0 | archived |" in listing
    assert (f"| ppo/seed_1 | curve so far: training, {stopped_at} episodes at its last checkpoint (not resumable "
            "from here) |") in listing
    # The archive's report shows that curve apart from the finished trials, up to its checkpoint.
    text = write_study_report(archive.path, episodes=2, progress=False).read_text()
    assert "## Trials still training" in text and "| ppo/seed_1 |" in text
    shown = pd.read_csv(archive.report_dir / "curves_in_progress.csv")
    assert set(shown["seed"]) == {1} and shown["episode"].max() == stopped_at
    assert (archive.report_dir / "in_progress_curves.png").stat().st_size > 1000
    assert set(pd.read_csv(archive.report_dir / "curves.csv")["seed"]) == {0}
    # A longer curve in the archive (as after a study lost with its machine and started again) stays.
    longer = json.loads(curve.manifest_file.read_text())
    longer["progress"]["episodes"] = 10 * stopped_at
    curve.manifest_file.write_text(json.dumps(longer))
    archive_study(study.path, archive.path)
    assert curve.manifest()["progress"]["episodes"] == 10 * stopped_at
    assert f"curve so far kept from an earlier archive ({10 * stopped_at} episodes" in (
        archive.path / "ARCHIVE.md").read_text()
    # Without checkpoints the archived run cannot be trained further, and says so.
    more = 2 * done.manifest()["progress"]["episodes"]
    assert main(["train", "--resume", str(kept.path), "--run.episodes", str(more)]) == 2
    assert "no valid checkpoint" in capsys.readouterr().err

    # Another study (on another machine: only the archive is read) takes the finished trial with --reuse,
    # and its report reads it from the final evaluation's cache (no model is loaded).
    assert finished_trials_by_config(archive.path) == {training_digest(first.config): kept.path}
    other, trials = started_study(tmp_path / "other")
    assert reuse_trials(trials, other, finished_trials_by_config(archive.path)) == {first.key: str(kept.path)}
    copied_model = other.run(first).final_model
    copied_model.unlink()  # a hard link to the archive's
    copied_model.write_bytes(b"not a model")  # would fail if it were loaded
    report = write_study_report(other.path, episodes=2, progress=False)
    assert "ppo/seed_1" in report.read_text() and len(json.loads((other.report_dir / "report.json").read_text()))

    # Archiving again adds what finished since, in place of its curve, and leaves what is there.
    Trainer.resume(study.trial_dir(second)).train(resume=True)
    final_evaluation(study.trial_dir(second), episodes=2)
    before = kept.final_model.stat().st_mtime_ns
    archive_study(study.path, archive.path)
    assert len(archive.run_dirs()) == 2 and kept.final_model.stat().st_mtime_ns == before
    assert "| ppo/seed_1 | archived |" in (archive.path / "ARCHIVE.md").read_text()
    assert curve.final_model.read_bytes() == training.final_model.read_bytes()
    assert not list(archive.trials_dir.glob("*/.*"))  # nothing left beside the trials
    text = write_study_report(archive.path, episodes=2, progress=False).read_text()
    assert "still training" not in text and not (archive.report_dir / "curves_in_progress.csv").exists()


def test_archive_mistakes_are_one_line_errors(tmp_path):
    study, (first, _) = started_study(tmp_path / "study")
    finish(study, first)
    archive = archive_study(study.path, tmp_path / "archive")
    cluttered = tmp_path / "cluttered"
    cluttered.mkdir()
    (cluttered / "notes.txt").write_text("mine")
    other = tmp_path / "other"
    other.mkdir()
    StudyDir(other).write_spec(spec_from_dict({**SPEC, "name": "another"}))
    cases = [(tmp_path / "nowhere", archive, "not a study directory"),
             (study.path, study.path, "another directory than the study's own"),
             (study.path, cluttered, "is not empty and holds no study"),
             (study.path, other, "holds another study ('another')")]
    for source, out, message in cases:
        with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
            archive_study(source, out)
    assert (cluttered / "notes.txt").read_text() == "mine" and sorted(p.name for p in cluttered.iterdir()) == [
        "notes.txt"]
    # No driver trains into an archive (its other trials have no checkpoints), nor is one archived again;
    # its report says where the rest is trained.
    for call in (lambda: resume_study(archive), lambda: run_study(spec_from_dict(SPEC), archive),
                 lambda: archive_study(archive, tmp_path / "again")):
        with pytest.raises(ConfigError, match="is an archive"):
            call()
    assert not (tmp_path / "again").exists()
    text = write_study_report(archive, episodes=2, progress=False).read_text()
    assert f"train the rest with `uav-marl study run tiny_archive --out DIR --reuse {archive}`" in text
    # An archived trial whose final model differs from the study's: not the same training.
    manifest = RunDir(archive / "trials" / "ppo" / "seed_0").manifest_file
    data = json.loads(manifest.read_text())
    data["final_model"]["sha256"] = "0" * 64
    manifest.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="final model differs"):
        archive_study(study.path, archive)
