"""`uav-marl study archive`: a study's finished trials, without checkpoints, that another study reuses, and the
curves so far of those still training."""

from __future__ import annotations

import dataclasses
import json
import logging
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import crash_after_first_checkpoint
from uav_marl.cli import main
from uav_marl.config import ConfigError, sha256
from uav_marl.evaluation_dir import EvaluationDir
from uav_marl.report import evaluated_run
from uav_marl.study import archive as archive_module
from uav_marl.study.archive import archive_study, archived_paths, curve_paths
from uav_marl.study.engine import resume_study, run_study
from uav_marl.study.final_eval import final_evaluation
from uav_marl.study.report import write_study_report
from uav_marl.study.reuse import (
    continued_record,
    copy_provenance,
    finished_trials_by_config,
    recorded_copies,
    reuse_trials,
    sources_used,
)
from uav_marl.study.spec import spec_from_dict
from uav_marl.study.studydir import EngineRecord, FinalEvalDir, StudyDir
from uav_marl.train.config import training_digest
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import CheckpointError, RunDir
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

    # The finished, evaluated trial with exactly the files its results need, byte for byte, and its final
    # model as the policy it acts with (the manifest names it, keyed by the trained model); of the one still
    # training, its curve so far.
    kept, curve = archive.run(first), archive.run(second)
    assert archive.run_dirs() == [kept.path, curve.path]
    assert sorted(p.name for p in kept.path.iterdir()) == sorted(
        [p.name for p in archived_paths(done)] + ["final_policy.zip"])
    training = study.run(second)
    assert sorted(p.name for p in curve.path.iterdir()) == sorted(p.name for p in curve_paths(training))
    for run, copy, paths in ((done, kept, (done.final_eval_dir / "info.json",)),
                             (training, curve, (training.manifest_file,))):
        for path in (run.train_csv, run.eval_csv, *paths):
            assert (copy.path / path.relative_to(run.path)).read_bytes() == path.read_bytes()
    kept_manifest, trained = kept.manifest(), done.manifest()
    assert kept_manifest["final_model"] == {"file": "final_policy.zip", "sha256": sha256(kept.final_policy),
                                            "trained_sha256": trained["final_model"]["sha256"]}
    assert {k: v for k, v in kept_manifest.items() if k != "final_model"} == {
        k: v for k, v in trained.items() if k != "final_model"}
    assert kept.trained_model_sha256() == done.trained_model_sha256()
    trained, policy = load_policy(done.path).model, load_policy(kept.path).model  # PPO's policy half acts alone
    obs = np.random.default_rng(0).uniform(-1, 1, (64, *trained.observation_space.shape)).astype(np.float32)
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0])
    assert yaml.safe_load(archive.spec_file.read_text()) == yaml.safe_load(study.spec_file.read_text())
    assert archive.read_engine() == study.read_engine()
    listing = (archive.path / "ARCHIVE.md").read_text()
    stopped_at = training.manifest()["progress"]["episodes"]
    assert "| ppo/seed_0 | archived |" in listing
    assert (f"| ppo/seed_1 | curve so far: stopped (`study resume` continues it); last checkpoint at {stopped_at:,} "
            "episodes (not resumable from here) |") in listing  # in `study status`'s words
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
    reused = reuse_trials(trials, other, finished_trials_by_config(archive.path))
    assert reused == {first.key: str(kept.path)}
    assert sources_used(trials, reused, finished_trials_by_config(archive.path)) == {archive.path}
    assert sources_used(trials, {}, finished_trials_by_config(archive.path)) == set()  # none taken, no record kept
    other.write_engine(EngineRecord(reused=reused, trial_configs=StudyDir.trial_configs(trials)))  # as `_start` does
    copied_model = other.run(first).final_policy
    copied_model.unlink()
    copied_model.write_bytes(b"not a model")  # would fail if it were loaded
    report = write_study_report(other.path, episodes=2, progress=False)
    assert "ppo/seed_1" in report.read_text() and len(json.loads((other.report_dir / "report.json").read_text()))
    # Its archive says which trial it took with --reuse, and from where.
    archive_study(other.path, tmp_path / "other_archive")
    assert (f"| ppo/seed_0 | archived (copied into the study with --reuse from {kept.path}) |\n| ppo/seed_1 | "
            "not archived: ") in (tmp_path / "other_archive" / "ARCHIVE.md").read_text()
    # A study continued from that archive (a new machine) names both steps back to the study that trained it.
    via = StudyDir(tmp_path / "other_archive").run(first).path
    third, trials = started_study(tmp_path / "third")
    assert reuse_trials(trials, third, finished_trials_by_config(via.parents[2])) == {
        first.key: f"{via}, copied there from {kept.path}"}
    # Archived again after a study continued from it, an archive that was its own source is named once.
    own = StudyDir(via.parents[2])
    own.write_engine(EngineRecord(reused={first.key: f"{via}, copied there from {kept.path}"}))
    assert copy_provenance(via, recorded_copies(own.path)) == f"{via}, copied there from {kept.path}"
    # It keeps the record of the drivers of an archive of the same study, before its own, and no other study's.
    own.write_engine(own.read_engine().with_driver("tiny_archive-1", 2, 1, "the earlier machine"))
    record = continued_record(EngineRecord().with_driver("tiny_archive-2", 1, 1, "this machine"), spec_from_dict(SPEC),
                              [own.path, archive.path])
    assert record.experiments == ("tiny_archive-1", "tiny_archive-2")
    assert record.recorded("machine") == ["the earlier machine", "this machine"]
    renamed = spec_from_dict({**SPEC, "name": "another_study"})
    assert continued_record(EngineRecord(), renamed, [own.path]) == EngineRecord()

    # Archiving again adds what finished since, in place of its curve, and leaves what is there.
    Trainer.resume(study.trial_dir(second)).train(resume=True)
    final_evaluation(study.trial_dir(second), episodes=2)
    before = kept.final_policy.stat().st_mtime_ns
    archive_study(study.path, archive.path)
    assert len(archive.run_dirs()) == 2 and kept.final_policy.stat().st_mtime_ns == before
    assert "| ppo/seed_1 | archived |" in (archive.path / "ARCHIVE.md").read_text()
    assert curve.trained_model_sha256() == sha256(training.final_model) and not curve.final_model.exists()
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
    data["final_model"]["trained_sha256"] = "0" * 64
    manifest.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="final model differs"):
        archive_study(study.path, archive)


def test_archiving_again_keeps_the_archives_drivers_and_a_refused_archive_changes_nothing(tmp_path, monkeypatch,
                                                                                         caplog):
    study, (first, _) = started_study(tmp_path / "study")
    finish(study, first)
    study.write_engine(study.read_engine().with_driver("tiny_archive-1", 2, 1, "this machine"))
    archive = StudyDir(archive_study(study.path, tmp_path / "archive"))
    # The archive also holds a driver of the study on a lost machine (the study was started again there).
    lost = EngineRecord().with_driver("tiny_archive-0", 1, 1, "a lost machine")
    record = archive.read_engine()
    archive.write_engine(dataclasses.replace(record, experiments=(*lost.experiments, *record.experiments),
                                             drivers={**lost.drivers, **record.drivers}))
    study.write_engine(study.read_engine().with_driver("tiny_archive-2", 1, 1, "this machine"))
    for _ in range(2):  # each driver once, the archive's earlier one first
        archive_study(study.path, archive.path)
        assert archive.read_engine().experiments == ("tiny_archive-0", "tiny_archive-1", "tiny_archive-2")
    assert archive.read_engine().recorded("machine") == ["a lost machine", "this machine", "this machine"]
    # A study whose finished trial differs from the archive's is refused before anything is written.
    kept = archive.run(first)
    manifest = json.loads(kept.manifest_file.read_text())
    manifest["final_model"]["trained_sha256"] = "0" * 64
    kept.manifest_file.write_text(json.dumps(manifest))
    before = {p: p.read_bytes() for p in (archive.engine_file, archive.archive_file, archive.spec_file)}
    with pytest.raises(ConfigError, match="final model differs"):
        archive_study(study.path, archive.path)
    assert {p: p.read_bytes() for p in before} == before
    # A new archive is marked as one before its engine.json lands: stopped half-way, no driver trains into it.
    def stopped_here(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(archive_module, "_archive_trial", stopped_here)
    with pytest.raises(KeyboardInterrupt):
        archive_study(study.path, tmp_path / "stopped")
    with pytest.raises(ConfigError, match="is an archive"):
        resume_study(tmp_path / "stopped")
    # A source whose drivers' record cannot be read is left out of a continued record, with a warning.
    (tmp_path / "stopped" / "engine.json").write_text("{not json")
    with caplog.at_level(logging.WARNING):
        assert continued_record(EngineRecord(), spec_from_dict(SPEC), [tmp_path / "stopped"]) == EngineRecord()
    assert "its drivers' record is left out" in caplog.text


TD3_SPEC = {**SPEC, "name": "tiny_td3_archive", "seeds": [0], "arms": {"td3": {"run": {"algo": "td3"}}}}


def test_an_archived_trial_acts_as_the_trained_model_from_a_fraction_of_its_bytes(tmp_path):
    study, spec = StudyDir(tmp_path / "study"), spec_from_dict(TD3_SPEC)
    study.path.mkdir()
    study.write_spec(spec)
    (trial,) = spec.trials()
    study.write_engine(EngineRecord(trial_configs=StudyDir.trial_configs([trial])))
    done = finish(study, trial)
    archive = StudyDir(archive_study(study.path, tmp_path / "archive"))
    kept = archive.run(trial)
    # TD3's actor alone: no critics, target networks or optimizer states.
    assert not kept.final_model.exists() and kept.final_policy.stat().st_size < done.final_model.stat().st_size / 4
    trained, policy = load_policy(done.path), load_policy(kept.path)
    assert policy.source["model_sha256"] == sha256(kept.final_policy)
    assert policy.source["trained_sha256"] == trained.source["trained_sha256"] == sha256(done.final_model)
    # An evaluation of the study's trial is one of its archive's, and the other way round (the same model).
    evaluation = EvaluationDir(tmp_path / "evaluation")
    assert evaluated_run(kept, {"runs": {"td3": trained.source}}, evaluation)[0] == "td3"
    assert evaluated_run(done, {"runs": {"archived": policy.source}}, evaluation)[0] == "archived"
    for name in ("num_timesteps", "_n_updates"):
        assert getattr(policy.model, name) == getattr(trained.model, name)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, *trained.model.observation_space.shape)).astype(np.float32)
    assert np.array_equal(policy.model.predict(obs, deterministic=True)[0],
                          trained.model.predict(obs, deterministic=True)[0])
    # The cached final evaluation stays valid (keyed by the trained model); another one from the acting
    # policy is the trained model's, number for number, budget included.
    cached = FinalEvalDir.of(kept).info()
    assert final_evaluation(kept.path, episodes=2) == cached
    again, reference = final_evaluation(kept.path, episodes=3), final_evaluation(done.path, episodes=3)
    drop = ("evaluation_seconds", "evaluated_at")
    assert {k: v for k, v in again.items() if k not in drop} == {k: v for k, v in reference.items() if k not in drop}
    for name in ("episodes.csv", "sweep.csv"):
        assert (kept.final_eval_dir / name).read_bytes() == (done.final_eval_dir / name).read_bytes()

    # An archive written when whole models were kept gets acting policies when archived into again.
    old = StudyDir(tmp_path / "old")
    shutil.copytree(archive.path, old.path)
    whole = old.run(trial)
    whole.final_policy.unlink()
    shutil.copy2(done.final_model, whole.final_model)
    shutil.copy2(done.manifest_file, whole.manifest_file)
    archive_study(study.path, old.path)
    assert sorted(p.name for p in whole.path.iterdir()) == sorted(p.name for p in kept.path.iterdir())
    assert whole.manifest() == kept.manifest()
    assert whole.final_policy.read_bytes() == kept.final_policy.read_bytes()  # the same parameters, the same bytes

    # A damaged or foreign acting policy is a one-line error, and nothing in it is unpickled.
    kept.final_policy.write_bytes(kept.final_policy.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_policy(kept.path)
    config = kept.config()
    info = {"format": 1, "algo": "ppo", "env_steps": 1, "gradient_updates": 1, "sb3_n_updates": 1,
            "trained_sha256": ""}
    foreign, marker = tmp_path / "foreign.zip", tmp_path / "unpickled"
    ours = json.dumps({**info, "algo": "td3"})
    for entries, message in (({"acting_policy.json": json.dumps(info)}, "of a 'ppo' model"),
                             ({"acting_policy.json": json.dumps({**info, "format": 9})}, "another format"),
                             ({"acting_policy.json": json.dumps({**info, "env_steps": "1"})}, "env_steps missing"),
                             ({"acting_policy.json": ours}, "not an acting-policy file"),
                             ({"acting_policy.json": ours, "policy.pth": pickle.dumps(TouchOnUnpickle(marker))},
                              "not plain tensors")):
        with zipfile.ZipFile(foreign, "w") as handle:
            for name, payload in entries.items():
                handle.writestr(name, payload)
        with pytest.raises(CheckpointError, match=message):
            config.algorithm.load_model(foreign, config, foreign.read_bytes())
    assert not marker.exists()


class TouchOnUnpickle:
    """Unpickling it creates a file: the proof that a loader unpickled it."""

    def __init__(self, path) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (self.path,))
