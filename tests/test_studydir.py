"""StudyDir: the study layout as every earlier version wrote it, engine.json's legacy forms brought
up to date, the trials with the configs the engine resolved (never the spec resolved again), and
the driver lock. No Ray: run directories are made by hand."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import pytest
import yaml
from filelock import FileLock

from uav_marl.config import ConfigError
from uav_marl.study.spec import spec_from_dict
from uav_marl.study.studydir import EngineRecord, FinalEvalDir, StudyDir
from uav_marl.train.config import save_train_config, train_config_to_dict
from uav_marl.train.rundir import RunDir

SPEC = {"name": "tiny", "train_preset": "smoke", "seeds": [0, 1],
        "arms": {"td3": {"run": {"algo": "td3"}}, "ppo": {"run": {"algo": "ppo"}}}, "compare": [["td3", "ppo"]]}


def legacy_study(folder: Path, engine: dict, spec: dict = SPEC) -> StudyDir:
    """A study directory as older code left it: study.yaml, engine.json as given, and the first
    trial's run directory with its config and a manifest."""
    folder.mkdir()
    (folder / "study.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    (folder / "engine.json").write_text(json.dumps(engine))
    return StudyDir(folder)


def fake_run(run_dir: Path, config) -> RunDir:
    run_dir.mkdir(parents=True)
    save_train_config(config, run_dir / "config.yaml")
    (run_dir / "manifest.json").write_text("{}")
    return RunDir(run_dir)


def test_the_layout_is_the_one_older_studies_have(tmp_path):
    study = StudyDir(tmp_path)
    trial = spec_from_dict(SPEC).trials()[1]
    assert (trial.arm, trial.seed) == ("ppo", 0)
    assert study.spec_file == tmp_path / "study.yaml" and study.engine_file == tmp_path / "engine.json"
    assert study.lock_file == tmp_path / "study.lock" and study.tune_dir == tmp_path / "tune"
    assert study.report_dir == tmp_path / "report"
    assert study.trial_dir(trial) == tmp_path / "trials" / "ppo" / "seed_0"
    assert study.copying_dir(trial) == tmp_path / "trials" / "ppo" / ".seed_0.copying"
    final = study.final_eval(trial)
    assert final.path == tmp_path / "trials" / "ppo" / "seed_0" / "final_eval"
    assert (final.episodes_file.name, final.sweep_file.name, final.info_file.name) == \
        ("episodes.csv", "sweep.csv", "info.json")
    assert not final.complete()
    final.path.mkdir(parents=True)
    final.info_file.write_text('{"episodes": 2}')
    assert final.complete() and final.info() == {"episodes": 2}
    assert FinalEvalDir.of(study.run(trial)) == final
    assert study.run_dirs() == [tmp_path / "trials" / "ppo" / "seed_0"]


@pytest.mark.parametrize(("engine", "storage"), [
    # The oldest form: one experiment named "tune", its storage the study's own folder (absolute).
    (lambda d: {"storage": str(d), "experiment": "tune", "address": None}, None),
    # A shared storage given at the start stays.
    (lambda d: {"storage": "s3://bucket/ray", "experiment": "tune", "address": "head:6379"}, "s3://bucket/ray"),
    # Drivers with experiments of their own, before drivers, concurrency and machine were kept.
    (lambda d: {"storage": None, "address": None, "reused": {}, "experiments": ["tiny-1"]}, None),
])
def test_legacy_engine_records_are_brought_up_to_date(tmp_path, engine, storage):
    study = legacy_study(tmp_path / "study", engine(tmp_path / "study"))
    record = study.read_engine()
    assert record.storage == storage and record.reused == {} and record.drivers == {}
    assert record.recorded("max_concurrent") == [] and record.trial_configs is None
    assert study.tune_storage(record) == (storage or str(study.tune_dir))
    study.write_engine(record)
    assert "experiment" not in json.loads(study.engine_file.read_text())
    assert study.read_engine() == record
    # A driver records its experiment, how many trials it ran at once, with how many CPUs, and where.
    later = record.with_driver("tiny-2", 3, 1, "a CPU, 8 cores").with_driver("tiny-3", 2, 1, "a CPU, 8 cores")
    assert later.experiments[-2:] == ("tiny-2", "tiny-3") and later.recorded("max_concurrent") == [3, 2]
    study.write_engine(later)
    assert study.read_engine() == later


def test_a_legacy_study_gets_the_configs_its_trials_ran(tmp_path):
    """Before engine.json kept the resolved configs: a trial that ran keeps the config it ran; a
    driver about to train the rest refuses it if that is not what the spec resolves to now."""
    study = legacy_study(tmp_path / "study", {"storage": None, "address": None})
    resolved = spec_from_dict(SPEC).trials()
    first = resolved[0]
    fake_run(study.trial_dir(first), first.config)
    assert study.trials() == resolved
    then = dataclasses.replace(first.config, td3=dataclasses.replace(first.config.td3, learning_rate=0.5))
    save_train_config(then, study.trial_dir(first) / "config.yaml")
    ran = study.trials(strict=False)
    assert ran[0].config == then and ran[1:] == resolved[1:]  # the report reads what ran
    with pytest.raises(ConfigError, match="another config than"):
        study.trials()


def test_the_trials_are_the_configs_the_engine_resolved(tmp_path, caplog):
    """engine.json's trial_configs win over the spec resolved now, even where the spec no longer
    resolves (a preset removed); a resume says so."""
    resolved = spec_from_dict(SPEC).trials()
    first = resolved[0]
    then = dataclasses.replace(first.config, td3=dataclasses.replace(first.config.td3, learning_rate=0.5))
    configs = {t.key: train_config_to_dict(then if t is first else t.config) for t in resolved}
    study = legacy_study(tmp_path / "study", EngineRecord(trial_configs=configs).to_dict())
    trials = study.trials()
    assert [t.key for t in trials] == [t.key for t in resolved]
    assert trials[0].config == then and trials[1:] == resolved[1:]
    with caplog.at_level(logging.WARNING, logger="uav_marl.study.studydir"):
        study.warn_if_spec_changed(trials)
    assert "other configs for td3/seed_0" in caplog.text
    # A preset that no longer exists: the study still has its trials.
    gone = legacy_study(tmp_path / "gone", EngineRecord(trial_configs=configs).to_dict(),
                        {**SPEC, "train_preset": "no-such-preset"})
    assert gone.trials() == trials
    with pytest.raises(ConfigError):
        spec_from_dict(yaml.safe_load(gone.spec_file.read_text()))
    # A study.yaml naming trials the study never started is an error naming them.
    grown = legacy_study(tmp_path / "grown", EngineRecord(trial_configs=configs).to_dict(),
                         {**SPEC, "seeds": [0, 1, 2]})
    with pytest.raises(ConfigError, match="no config for td3/seed_2, ppo/seed_2"):
        grown.trials()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="uav_marl.study.studydir"):
        gone.warn_if_spec_changed(trials)
    assert "no longer resolves" in caplog.text


def test_one_driver_holds_the_study(tmp_path):
    study = legacy_study(tmp_path / "study", {})
    with study.lock(), pytest.raises(ConfigError, match="in use by another `uav-marl study` driver"), study.lock():
        pass
    with FileLock(study.lock_file), pytest.raises(ConfigError, match="in use"), study.lock():
        pass
    with study.lock():  # released after each use
        assert study.lock_file.exists()


def test_a_folder_without_a_spec_is_not_a_study(tmp_path):
    with pytest.raises(ConfigError, match="not a study directory"):
        StudyDir(tmp_path).check_study()


def test_only_studydir_spells_the_study_layout():
    """Outside studydir.py, the study package, the demo and the benchmarks name no file or folder
    of a study directory (prose aside: docstrings and sentences): a change of layout is a change there."""
    import ast

    root = Path(__file__).resolve().parents[1] / "uav_marl"
    names = ("study.yaml", "engine.json", "study.lock", "final_eval", "info.json", "episodes.csv", ".copying")
    paths = [p for p in sorted((root / "study").glob("*.py")) if p.name != "studydir.py"]
    for path in [*paths, root / "demo.py", *sorted((root / "bench").glob("*.py"))]:
        tree = ast.parse(path.read_text())
        docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
        strings = [node.value for node in ast.walk(tree) if isinstance(node, ast.Constant)
                   and isinstance(node.value, str) and " " not in node.value and id(node) not in docstrings]
        assert not [s for s in strings if any(name in s for name in names)], path.name
