"""Nothing outside a run directory is deleted or overwritten, and a run that is training can be
evaluated (issue 26, points 2 and 3), each reproduced as the red team ran it.

- a manifest naming ``../../../victim_rel`` or an absolute path is refused before pruning could
  delete either; checkpoint names are plain folders directly under checkpoints/;
- what a writer killed mid-checkpoint leaves in checkpoints/ is removed on the next resume (only
  the project's own names), and a checkpoint caught mid re-save is put back;
- ``report --out`` refuses a folder holding other files than its own earlier report, and a folder
  inside a run directory; re-evaluating or re-reporting into a folder leaves no stale file;
- evaluating a run while its trainer checkpoints and prunes loads a consistent checkpoint.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from conftest import Crash, crash_after_first_checkpoint
from uav_marl import ConfigError
from uav_marl.cli import main
from uav_marl.evaluation_dir import EvaluationDir
from uav_marl.report import report_from_folders
from uav_marl.train import checkpoint as checkpoint_module
from uav_marl.train.checkpoint import CheckpointError
from uav_marl.train.config import make_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import RunDir, check_checkpoint_name, sha256
from uav_marl.train.runner import resume, train


def eight_episodes(**extra):
    return make_train_config("smoke", **{"run__algo": "ppo", "run__episodes": 8, "run__checkpoint_every_episodes": 4,
                                         **extra})


def metrics(run_dir, kind):
    return pd.read_csv(RunDir(run_dir).metrics_csv(kind)).drop(columns=["wall_seconds"])


def assert_same_metrics(run_dir, reference):
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(run_dir, kind), metrics(reference, kind))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A finished 8-episode PPO run with checkpoints at 4 and 8 episodes."""
    return train(eight_episodes(), tmp_path_factory.mktemp("reference") / "run")


def crashed_run(run_dir, monkeypatch, config=None):
    """A run killed right after its first checkpoint (4 of 8 episodes)."""
    crash_after_first_checkpoint(monkeypatch, lambda: train(config or eight_episodes(), run_dir))
    return RunDir(run_dir)


def victim(path: Path) -> Path:
    """A folder outside the run that must survive everything done to the run."""
    path.mkdir(parents=True)
    (path / "precious.txt").write_text("not the run's\n")
    return path


def survived(path: Path) -> bool:
    return (path / "precious.txt").read_text() == "not the run's\n"


# --- point 2: checkpoint names from a manifest ---------------------------------------------------------


@pytest.mark.slow
def test_a_manifest_naming_folders_outside_checkpoints_is_refused_and_they_survive(tmp_path, monkeypatch, capsys):
    # The red team's case: the manifest's oldest entries name ../../../victim_rel and an absolute
    # path; the resume's next checkpoint dropped them, and pruning rmtree'd both folders.
    run = crashed_run(tmp_path / "a" / "b" / "run", monkeypatch, eight_episodes(run__keep_checkpoints=1))
    relative = victim((run.checkpoints_dir / "../../../victim_rel").resolve())
    absolute = victim(tmp_path / "victim_abs")
    assert relative == tmp_path / "a" / "victim_rel"  # beside the run's parent, outside the run
    manifest = run.manifest()
    manifest["checkpoints"][:0] = [{"name": "../../../victim_rel", "files": {}},
                                   {"name": str(absolute), "files": {}}]
    run.write_manifest(manifest)
    with pytest.raises(CheckpointError, match=r"checkpoint name '\.\./\.\./\.\./victim_rel' is not one uav-marl "
                                              r"writes.*the manifest was edited"):
        resume(run.path)
    assert main(["train", "--resume", str(run.path)]) == 2
    err = capsys.readouterr().err
    assert "is not one uav-marl writes" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(CheckpointError, match="is not one uav-marl writes"):
        load_policy(run.path)
    manifest["checkpoints"][:2] = [{"name": str(absolute), "files": {}}]
    run.write_manifest(manifest)
    with pytest.raises(CheckpointError, match=f"checkpoint name '{absolute}' is not one uav-marl writes"):
        resume(run.path)
    assert survived(relative) and survived(absolute)
    for name in ("ckpt_1", "ckpt_000000004/..", ".ckpt_000000004.tmp", "", "..", None):
        manifest["checkpoints"][:1] = [{"name": name, "files": {}}]
        run.write_manifest(manifest)
        with pytest.raises(CheckpointError, match="is not one uav-marl writes"):
            run.manifest()
    manifest["checkpoints"][:1] = []
    manifest["checkpoints"][0]["files"]["../../../victim_rel/precious.txt"] = "0" * 64
    run.write_manifest(manifest)
    with pytest.raises(CheckpointError, match=r"lists '\.\./\.\./\.\./victim_rel/precious.txt', not a plain file"):
        resume(run.path)
    assert survived(relative) and survived(absolute)


def test_checkpoint_folders_are_plain_names_and_removing_one_never_follows_a_link(tmp_path):
    run = RunDir(tmp_path / "run")
    assert run.checkpoint_dir("ckpt_000000004") == run.checkpoints_dir / "ckpt_000000004"
    assert check_checkpoint_name(RunDir.checkpoint_name(12)) == "ckpt_000000012"
    for name in ("../x", "/etc", "ckpt_000000004/../../x", "ckpt_000000004\n", "ckpt_"):
        with pytest.raises(CheckpointError, match="is not one uav-marl writes"):
            run.checkpoint_dir(name)
    outside = victim(tmp_path / "outside")
    run.checkpoints_dir.mkdir(parents=True)
    (run.checkpoints_dir / "ckpt_000000004").symlink_to(outside, target_is_directory=True)
    run.remove_checkpoint("ckpt_000000004")
    assert not (run.checkpoints_dir / "ckpt_000000004").exists() and survived(outside)
    (run.checkpoints_dir / "ckpt_000000008").mkdir()
    (run.checkpoints_dir / "ckpt_000000008" / "model.zip").write_bytes(b"x")
    run.remove_checkpoint("ckpt_000000008")
    assert not (run.checkpoints_dir / "ckpt_000000008").exists()


# --- point 2: checkpoints orphaned by a kill ---------------------------------------------------------------


@pytest.mark.slow
def test_what_a_kill_mid_checkpoint_leaves_is_removed_on_the_next_resume(tmp_path, reference, monkeypatch, caplog):
    # Killed while writing the second checkpoint: its staging folder is left half-written.
    run = RunDir(tmp_path / "run")
    original = checkpoint_module._fsync_dir
    calls = []

    def die_writing_the_second(path):
        calls.append(path)
        if path.name == ".ckpt_000000008.tmp":
            raise Crash
        original(path)

    monkeypatch.setattr(checkpoint_module, "_fsync_dir", die_writing_the_second)
    with pytest.raises(Crash):
        train(eight_episodes(), run.path)
    monkeypatch.setattr(checkpoint_module, "_fsync_dir", original)
    assert (run.checkpoints_dir / ".ckpt_000000008.tmp" / "model.zip").is_file()
    # ... and what other kills leave: a checkpoint renamed into place that the manifest never
    # named, one pruned halfway, a re-save's aside copy; beside them, files that are not ours.
    for name in ("ckpt_000000012", "ckpt_000000002", ".ckpt_000000002.old"):
        (run.checkpoints_dir / name).mkdir()
        (run.checkpoints_dir / name / "model.zip").write_bytes(b"half")
    outside = victim(tmp_path / "outside")
    (run.checkpoints_dir / "ckpt_000000016").symlink_to(outside, target_is_directory=True)
    (run.checkpoints_dir / "notes.txt").write_text("mine\n")
    (run.checkpoints_dir / "ckpt_backup").mkdir()
    resume(run.path)
    assert_same_metrics(run.path, reference)
    kept = [entry["name"] for entry in run.manifest()["checkpoints"]]
    assert sorted(p.name for p in run.checkpoints_dir.iterdir()) == sorted([*kept, "ckpt_backup", "notes.txt"])
    assert survived(outside)
    assert "removed what an interrupted checkpoint write left in checkpoints/: .ckpt_000000002.old, " \
           ".ckpt_000000008.tmp, ckpt_000000002, ckpt_000000012, ckpt_000000016" in caplog.text


@pytest.mark.slow
def test_a_checkpoint_dropped_from_the_manifest_but_not_yet_pruned_is_removed_on_resume(tmp_path, monkeypatch):
    # keep_checkpoints 1: the second checkpoint's manifest drops the first; killed before pruning it.
    run = RunDir(tmp_path / "run")
    original = RunDir.write_manifest

    def write_then_die(self, manifest):
        original(self, manifest)
        if [e["name"] for e in manifest["checkpoints"]] == ["ckpt_000000008"]:
            raise Crash

    monkeypatch.setattr(RunDir, "write_manifest", write_then_die)
    with pytest.raises(Crash):
        train(eight_episodes(run__keep_checkpoints=1, run__episodes=12), run.path)
    monkeypatch.setattr(RunDir, "write_manifest", original)
    assert sorted(p.name for p in run.checkpoints_dir.iterdir()) == ["ckpt_000000004", "ckpt_000000008"]
    resume(run.path)
    assert sorted(p.name for p in run.checkpoints_dir.iterdir()) == ["ckpt_000000012"]
    assert RunDir(run.path).finished()


@pytest.mark.slow
def test_a_checkpoint_killed_mid_re_save_is_put_back(tmp_path, reference, monkeypatch):
    # Re-saving a name moves the old copy aside first: killed there, the aside copy is the one the
    # manifest records, and it must come back rather than be removed as a leftover.
    run = crashed_run(tmp_path / "run", monkeypatch)
    entry = run.manifest()["checkpoints"][-1]
    aside = run.checkpoint(entry["name"]).aside()
    shutil.copytree(run.checkpoint(entry["name"]).path, aside.path)
    (run.checkpoint(entry["name"]).model_file).write_bytes(b"the new copy, half written")
    resume(run.path)
    assert not aside.path.exists()
    assert_same_metrics(run.path, reference)


# --- point 2: report and evaluation folders -------------------------------------------------------------


def evaluate(out, *options):
    return main(["evaluate", "static", "hover_oracle", "--out", str(out), "--episodes", "1", "--scenarios",
                 "eval-a", *options])


SWEEP = ("--sweep-speeds", "0", "8", "--sweep-episodes", "1")


def test_report_out_refuses_a_folder_that_is_not_its_own_report(tmp_path, capsys):
    evaluation = tmp_path / "evaluation"
    assert evaluate(evaluation, *SWEEP) == 0
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "report.md").write_text("my own report\n")
    assert main(["report", "--evaluation", str(evaluation), "--out", str(foreign)]) == 2
    assert "holds other files, not a report of uav-marl report" in capsys.readouterr().err
    assert sorted(p.name for p in foreign.iterdir()) == ["report.md"]
    assert (foreign / "report.md").read_text() == "my own report\n"
    study_report = tmp_path / "study_report"  # a study's report.json is not one of ours either
    study_report.mkdir()
    (study_report / "report.json").write_text(json.dumps({"study": {"name": "x"}}))
    with pytest.raises(ConfigError, match="not a report of uav-marl report"):
        report_from_folders(evaluation, [], study_report)
    with pytest.raises(ConfigError, match="not a report of uav-marl report"):
        report_from_folders(evaluation, [], evaluation)  # nor is the evaluation itself
    out = tmp_path / "report"
    report_from_folders(evaluation, [], out)
    assert json.loads((out / "report.json").read_text())["written_by"] == "uav-marl report"
    (out / "notes.txt").write_text("mine\n")
    assert (out / "wind_resilience.png").is_file()
    # re-evaluated without the sweep, the report again: its earlier sweep figure goes, nothing else
    assert evaluate(evaluation, "--no-sweep") == 0
    report_from_folders(evaluation, [], out)
    assert not (out / "wind_resilience.png").exists()
    assert "wind_resilience" not in (out / "report.md").read_text()
    assert (out / "notes.txt").read_text() == "mine\n"
    assert set(json.loads((out / "report.json").read_text())["files"]) == \
        {p.name for p in out.iterdir()} - {"report.json", "notes.txt"}


@pytest.mark.slow
def test_report_out_refuses_a_folder_inside_a_run_directory(tmp_path, reference, capsys):
    evaluation = tmp_path / "evaluation"
    assert evaluate(evaluation, "--no-sweep") == 0
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    before = sorted(str(p.relative_to(run)) for p in run.rglob("*"))
    for out in (run, run / "report", run / "checkpoints" / "report", run / "metrics"):
        assert main(["report", "--evaluation", str(evaluation), "--out", str(out)]) == 2
        assert f"is inside the run directory {run.resolve()}" in capsys.readouterr().err
    assert sorted(str(p.relative_to(run)) for p in run.rglob("*")) == before


def test_re_evaluating_leaves_no_stale_file_and_keeps_others(tmp_path, capsys):
    out = tmp_path / "evaluation"
    assert evaluate(out, *SWEEP) == 0
    assert (out / "sweep.csv").is_file()
    (out / "notes.txt").write_text("mine\n")
    # The red team's case: a --no-sweep re-run kept the old sweep.csv, and the report plotted a
    # policy that this evaluation never ran.
    assert main(["evaluate", "static", "--out", str(out), "--episodes", "1", "--scenarios", "eval-a",
                 "--no-sweep"]) == 0
    assert not (out / "sweep.csv").exists() and (out / "notes.txt").read_text() == "mine\n"
    folder = EvaluationDir(out)
    assert set(folder.info()["files"]) == {"episodes.csv", "summary.csv", "summary.md",
                                           "summary_eval_scenarios.csv", "trajectories.npz"}
    assert folder.sweep() is None
    report = report_from_folders(out, [], tmp_path / "report")
    assert not (tmp_path / "report" / "wind_resilience.png").exists() and "hover_oracle" not in report.read_text()
    # a sweep.csv this evaluation does not record is not taken for its own, nor removed by the next
    (out / "sweep.csv").write_text("speed,mine\n0,1\n")
    assert folder.sweep() is None
    assert evaluate(out, "--no-sweep") == 0
    assert (out / "sweep.csv").read_text() == "speed,mine\n0,1\n" and folder.sweep() is None


def test_an_evaluation_is_read_only_as_written(tmp_path, monkeypatch):
    out = tmp_path / "evaluation"
    assert evaluate(out, "--no-sweep") == 0
    summary = out / "summary_eval_scenarios.csv"
    original = summary.read_bytes()
    summary.write_bytes(original[:-20])  # truncated
    with pytest.raises(ConfigError, match=r"summary_eval_scenarios\.csv: differs from what the evaluation wrote"):
        report_from_folders(out, [], tmp_path / "report")
    summary.write_bytes(original.splitlines(keepends=True)[0])  # a row removed
    with pytest.raises(ConfigError, match="differs from what the evaluation wrote"):
        report_from_folders(out, [], tmp_path / "report")
    summary.unlink()
    with pytest.raises(ConfigError, match=r"summary_eval_scenarios\.csv of this evaluation is missing"):
        report_from_folders(out, [], tmp_path / "report")
    # killed while writing: the folder says so, and evaluating into it again repairs it
    import uav_marl.evaluation_dir as evaluation_dir_module

    def die(*args):
        raise Crash

    monkeypatch.setattr(evaluation_dir_module, "save_trajectories", die)
    with pytest.raises(Crash):
        evaluate(out, "--no-sweep")
    monkeypatch.undo()
    with pytest.raises(ConfigError, match="an evaluation was being written here when it stopped; evaluate again"):
        report_from_folders(out, [], tmp_path / "report")
    assert evaluate(out, "--no-sweep") == 0
    assert report_from_folders(out, [], tmp_path / "report").is_file()


# --- point 3: evaluating a run that is training ------------------------------------------------------------


def training_at_episode_4(run_dir: Path, reference: Path) -> tuple[RunDir, dict, Path]:
    """A copy of `reference` as it was while training, right after its checkpoint at episode 4;
    returns it, the entry of the checkpoint at 8 and where that checkpoint waits to be written."""
    shutil.copytree(reference, run_dir)
    run = RunDir(run_dir)
    manifest = run.manifest()
    first, second = manifest["checkpoints"]
    pending = run_dir.parent / "pending_ckpt"
    shutil.move(run.checkpoint(second["name"]).path, pending)
    run.final_model.unlink()
    manifest.update(finished=False, checkpoints=[first], progress={"episodes": 4})
    manifest.pop("final_model")
    run.write_manifest(manifest)
    return run, second, pending


@pytest.mark.slow
def test_evaluating_a_training_run_takes_a_consistent_checkpoint(tmp_path, reference, monkeypatch, capsys):
    # The red team's case: 5 of 5 evaluations of a run that was training failed with
    # FileNotFoundError, its trainer pruning the checkpoint between choosing and loading it.
    # Here the trainer moves on exactly there: the next checkpoint is renamed into place, the
    # manifest names it alone (keep_checkpoints 1), the chosen one is pruned.
    run, second, pending = training_at_episode_4(tmp_path / "run", reference)
    original = RunDir.model_file
    moves = []

    def choose_then_trainer_moves_on(self, *args, **kwargs):
        chosen = original(self, *args, **kwargs)
        if not moves:
            moves.append(chosen[0])
            shutil.move(pending, self.checkpoint(second["name"]).path)
            manifest = self.manifest()
            dropped = manifest["checkpoints"]
            manifest.update(checkpoints=[second], progress={"episodes": 8})
            self.write_manifest(manifest)
            for entry in dropped:
                shutil.rmtree(self.checkpoint_dir(entry["name"]))
        return chosen

    monkeypatch.setattr(RunDir, "model_file", choose_then_trainer_moves_on)
    policy = load_policy(run.path)
    assert moves == [run.checkpoint("ckpt_000000004").model_file]
    assert policy.source["model"] == "checkpoints/ckpt_000000008/model.zip"
    assert policy.source["model_sha256"] == second["files"]["model.zip"]
    assert not run.checkpoint_dir("ckpt_000000004").exists()

    # the same through the command, the trainer now re-saving the chosen name with other bytes
    run, second, pending = training_at_episode_4(tmp_path / "run2", reference)
    moves.clear()

    def choose_then_trainer_re_saves(self, *args, **kwargs):
        chosen = original(self, *args, **kwargs)
        if not moves:
            moves.append(chosen[0])
            first = self.manifest()["checkpoints"][0]
            target = self.checkpoint(first["name"]).path
            shutil.rmtree(target)
            shutil.move(pending, target)
            manifest = self.manifest()
            manifest.update(checkpoints=[{**first, "files": second["files"]}])
            self.write_manifest(manifest)
        return chosen

    monkeypatch.setattr(RunDir, "model_file", choose_then_trainer_re_saves)
    out = tmp_path / "evaluation"
    assert main(["evaluate", f"training={run.path}", "--out", str(out), "--episodes", "1", "--scenarios", "eval-a",
                 "--no-sweep"]) == 0
    assert moves and EvaluationDir(out).info()["runs"]["training"]["model_sha256"] == second["files"]["model.zip"]


@pytest.mark.slow
def test_a_damaged_model_is_still_refused_at_once(tmp_path, reference, monkeypatch):
    # With a manifest that does not move, a model that changes after it was verified is damage,
    # not a trainer moving on: one CheckpointError, no retry loop.
    run, _, _ = training_at_episode_4(tmp_path / "run", reference)
    original = RunDir.model_file
    calls = []

    def choose_then_damage(self, *args, **kwargs):
        chosen = original(self, *args, **kwargs)
        calls.append(chosen)
        chosen[0].write_bytes(b"damaged")
        return chosen

    monkeypatch.setattr(RunDir, "model_file", choose_then_damage)
    with pytest.raises(CheckpointError, match=r"ckpt_000000004/model.zip: corrupted \(checksum differs"):
        load_policy(run.path)
    assert len(calls) == 1
    assert sha256(run.checkpoint("ckpt_000000004").model_file) != calls[0][1]
