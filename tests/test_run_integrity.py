"""Run directories that cannot be corrupted: one writer, a resume that trusts only what the run
wrote, checkpoints that load without running code, evaluations and reports that cannot
mislabel, files that honour the umask, and the wind-resilience figure relative to hover_oracle."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import pickle
import shutil
import socket
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import cloudpickle
import numpy as np
import pandas as pd
import pytest
import yaml

import uav_marl
from conftest import crash_after_first_checkpoint
from uav_marl import ConfigError, make_config
from uav_marl.cli import main
from uav_marl.controllers import make_controller
from uav_marl.evaluation import run_evaluation, wind_sweep
from uav_marl.evaluation_dir import EvaluationDir
from uav_marl.report import relative_sweep, report_from_folders, sweep_figure
from uav_marl.train import runner
from uav_marl.train.algorithms import ExplorationSchedule
from uav_marl.train.checkpoint import FORMAT, CheckpointError, load_model
from uav_marl.train.config import make_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import RunDir, RunLockedError, sha256
from uav_marl.train.runner import ResumeError, resume, train
from uav_marl.train.state_codec import decode_state, encode_state


def metrics(run_dir, kind):
    return pd.read_csv(RunDir(run_dir).metrics_csv(kind)).drop(columns=["wall_seconds"])


def assert_same_metrics(run_dir, reference):
    for kind in ("train", "eval"):
        rows = metrics(run_dir, kind)
        assert not rows.duplicated().any()
        pd.testing.assert_frame_equal(rows, metrics(reference, kind))


def eight_episodes(algo="td3", **extra):
    return make_train_config("smoke", run__algo=algo, run__episodes=8, run__checkpoint_every_episodes=4, **extra)


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    root = tmp_path_factory.mktemp("references")
    return {algo: train(eight_episodes(algo), root / algo) for algo in ("td3", "ppo")}


def crashed_run(run_dir, config, monkeypatch):
    """A run that died right after its first checkpoint (4 of 8 episodes)."""
    crash_after_first_checkpoint(monkeypatch, lambda: train(config, run_dir))
    assert RunDir(run_dir).manifest()["progress"]["episodes"] == 4
    return run_dir


# --- one writer -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path, references, capsys):
    run = RunDir(tmp_path / "run")
    holder = rf"process {os.getpid()} on {socket.gethostname()}, started 20\d\d-"
    with run.lock("the first writer"):
        with pytest.raises(RunLockedError, match=holder):
            train(make_train_config("smoke"), run.path)
        assert not run.config_file.exists()  # refused before writing anything
    finished = RunDir(tmp_path / "finished")
    shutil.copytree(references["ppo"], finished.path)
    with finished.lock("the first resume"):
        with pytest.raises(RunLockedError, match=holder):
            resume(finished.path, run__episodes=12)
        assert main(["train", "--resume", str(finished.path), "--run.episodes", "12"]) == 2
    assert "is in use by process" in capsys.readouterr().err
    assert not finished.lock_info_file.exists() and not run.lock_info_file.exists()  # released


@pytest.mark.slow
def test_a_lock_left_by_a_dead_process_does_not_block(tmp_path):
    run_dir = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from uav_marl.train.rundir import RunDir\n"
         f"with RunDir({str(run_dir)!r}).lock('holder'):\n    print('held', flush=True); time.sleep(120)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        second = subprocess.run([sys.executable, "-m", "uav_marl.cli", "train", "--preset", "smoke", "--run-dir",
                                 str(run_dir)], capture_output=True, text=True, timeout=300)
        assert second.returncode == 2
        assert f"is in use by process {holder.pid}" in second.stderr and not (run_dir / "metrics").exists()
    finally:
        holder.kill()  # SIGKILL: no clean-up, the lock file and its holder record stay behind
        holder.wait()
    assert RunDir(run_dir).lock_info_file.exists()
    train(make_train_config("smoke"), run_dir)
    assert RunDir(run_dir).finished()


# --- resume trusts nothing it did not write -----------------------------------------------------------


@pytest.mark.slow
def test_resume_options_are_validated_then_applied_or_refused(tmp_path, references, capsys):
    run = tmp_path / "run"
    shutil.copytree(references["td3"], run)
    with pytest.raises(SystemExit) as exit_info:  # validated first: 5 is out of range
        main(["train", "--resume", str(run), "--seed", "7", "--td3.learning-rate", "5"])
    assert exit_info.value.code == 2 and "td3.learning_rate: got 5" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--seed", "7", "--td3.learning-rate", "0.001"]) == 2
    err = capsys.readouterr().err
    assert "cannot change run.seed, td3.learning_rate" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ResumeError, match=r"cannot change env\.wind\.constant_speed"):
        resume(run, env__wind__constant_speed=3.0)
    with pytest.raises(ResumeError, match="already trained 8 episodes"):
        resume(run, run__episodes=6)
    before = (run / "final_model.zip").read_bytes()
    assert main(["train", "--resume", str(run), "--run.progress"]) == 0  # sound, but nothing is left to do
    assert "already finished" in capsys.readouterr().err
    assert (run / "final_model.zip").read_bytes() == before
    assert RunDir(run).config() == RunDir(references["td3"]).config()


@pytest.mark.slow
def test_more_episodes_extend_a_finished_run_exactly(tmp_path, references):
    run = train(make_train_config("smoke", run__algo="ppo", run__episodes=4, run__checkpoint_every_episodes=4),
                tmp_path / "run")
    resume(run, run__episodes=8)
    assert_same_metrics(run, references["ppo"])  # PPO has no budget-dependent schedule
    assert RunDir(run).finished() and RunDir(run).config() == RunDir(references["ppo"]).config()
    assert load_policy(run).source["model"] == "final_model.zip"


@pytest.mark.slow
def test_the_manifest_records_the_code_revision_and_a_resume_with_other_code(tmp_path, monkeypatch, caplog):
    root = Path(uav_marl.__file__).resolve().parents[1]
    run = crashed_run(tmp_path / "run", eight_episodes("ppo"), monkeypatch)
    started = RunDir(run).manifest()["code_revision"]
    if (root / ".git").exists():
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert started.removesuffix("+dirty") == head.strip()
    else:
        assert started is None
    monkeypatch.setattr(runner, "code_revision", lambda: "f00d+dirty")
    resume(run)
    assert RunDir(run).manifest()["resumed_with_revisions"] == ["f00d+dirty"]
    assert "resuming with the code at f00d+dirty" in caplog.text


@pytest.mark.slow
def test_an_extended_td3_run_keeps_the_exploration_schedule_it_started_with(tmp_path):
    config = make_train_config("smoke", run__episodes=4, td3__exploration_decay_fraction=1.0)
    run = train(config, tmp_path / "run")
    resume(run, run__episodes=8)
    rows = metrics(run, "train")
    schedule = ExplorationSchedule.from_config(config.td3, config.total_steps)
    assert list(rows["episode"]) == list(range(1, 9))
    np.testing.assert_allclose(rows["exploration_sigma"], [schedule(s) for s in rows["env_steps"]])


@pytest.mark.slow
def test_an_edited_config_is_refused_naming_the_fields(tmp_path, references, monkeypatch):
    run = crashed_run(tmp_path / "run", eight_episodes(), monkeypatch)
    config_file = RunDir(run).config_file
    original = config_file.read_text()
    data = yaml.safe_load(original)
    data["td3"]["learning_rate"] = 0.01
    data["env"]["wind"]["constant_speed"] = 9.0
    config_file.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ResumeError, match=r"edited after the run wrote it \(td3.learning_rate, "
                                          r"env.wind.constant_speed differ from checkpoint ckpt_000000004\)"):
        resume(run)
    data = yaml.safe_load(original)
    data["run"]["episodes"] = 12  # even a change --resume would accept is refused when made by hand
    config_file.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ResumeError, match=r"\(run.episodes differ"):
        resume(run)
    config_file.write_text(original)
    resume(run)
    assert_same_metrics(run, references["td3"])


@pytest.mark.slow
def test_lost_metrics_rows_are_restored_from_the_checkpoint(tmp_path, references, monkeypatch, capsys):
    run = RunDir(crashed_run(tmp_path / "run", eight_episodes(), monkeypatch))
    run.train_csv.unlink()
    lines = run.eval_csv.read_bytes().splitlines(keepends=True)
    run.eval_csv.write_bytes(b"".join(lines[:2]))  # truncated: the header and one row are left
    resume(run.path)
    err = capsys.readouterr().err
    assert "metrics/train.csv was missing; restored its 4 rows from checkpoint ckpt_000000004" in err
    assert "metrics/eval.csv had lost rows (1 of 4); restored them from checkpoint ckpt_000000004" in err
    assert_same_metrics(run.path, references["td3"])


@pytest.mark.slow
def test_rows_are_never_duplicated(tmp_path, references, monkeypatch):
    run = RunDir(crashed_run(tmp_path / "run", eight_episodes(), monkeypatch))
    with open(run.train_csv, "ab") as handle:  # rows a dying process wrote after its checkpoint
        handle.write(run.train_csv.read_bytes().splitlines(keepends=True)[-1] * 3)
    resume(run.path)
    assert_same_metrics(run.path, references["td3"])


@pytest.mark.slow
def test_a_checkpoint_whose_metrics_copy_is_damaged_is_not_used(tmp_path, monkeypatch):
    run = RunDir(crashed_run(tmp_path / "run", eight_episodes(), monkeypatch))
    entry = run.manifest()["checkpoints"][-1]
    copy = run.checkpoint(entry["name"]).metrics_copy("train")
    copy.write_text(copy.read_text()[:-10])
    with pytest.raises(CheckpointError, match=r"no valid checkpoint to resume from: checkpoint ckpt_000000004: "
                                              r"train.csv is corrupted or truncated"):
        resume(run.path)


# --- loading a run executes no code -------------------------------------------------------------------


@contextlib.contextmanager
def no_unpickling(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    class Refusing:
        def __init__(self, *args, **kwargs):
            refuse()

    for module in (pickle, cloudpickle):
        monkeypatch.setattr(module, "load", refuse)
        monkeypatch.setattr(module, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", Refusing)
    yield
    monkeypatch.undo()


@pytest.mark.slow
def test_checkpoints_are_json_and_npz_and_load_without_unpickling(tmp_path, references, monkeypatch):
    run = RunDir(crashed_run(tmp_path / "run", eight_episodes(), monkeypatch))
    entry = run.manifest()["checkpoints"][-1]
    checkpoint = run.checkpoint(entry["name"])
    assert sorted(entry["files"]) == ["eval.csv", "model.zip", "replay_buffer.npz", "state.json", "state.npz",
                                      "train.csv"]
    assert json.loads(checkpoint.state_file.read_text())["format"] == FORMAT
    for arrays in (checkpoint.arrays_file, checkpoint.replay_buffer_file):
        with np.load(arrays, allow_pickle=False) as data:
            assert data.files
    with no_unpickling(monkeypatch):
        resume(run.path)
        policy = load_policy(run.path)
    assert_same_metrics(run.path, references["td3"])
    assert policy.source["model_sha256"] == sha256(run.final_model)


@pytest.mark.slow
def test_a_model_file_is_loaded_without_its_pickles_and_refused_with_unknown_ones(tmp_path, references, monkeypatch):
    config = RunDir(references["td3"]).config()
    model_file = tmp_path / "model.zip"

    def rewrite(change):
        with zipfile.ZipFile(RunDir(references["td3"]).final_model) as source, \
                zipfile.ZipFile(model_file, "w") as target:
            for item in source.infolist():
                content = source.read(item)
                if item.filename == "data":
                    data = json.loads(content)
                    change(data)
                    content = json.dumps(data).encode()
                target.writestr(item, content)

    garbage = {":type:": "<class 'type'>", ":serialized:": base64.b64encode(b"\x80\x04not a pickle").decode()}
    rewrite(lambda data: data.update(policy_class=garbage, action_space=garbage))  # known entries: rebuilt
    with no_unpickling(monkeypatch):
        model = load_model(model_file, config)
    assert model.policy.__class__.__name__ == "PaperTD3Policy"  # the policy class our TD3 trains with
    rewrite(lambda data: data.update(payload=garbage))  # an entry nothing rebuilds: refused, never unpickled
    with no_unpickling(monkeypatch), pytest.raises(CheckpointError, match=r"pickled entry 'payload'.*refusing"):
        load_model(model_file, config)


@pytest.mark.slow
def test_pickled_or_foreign_state_is_refused(tmp_path, monkeypatch):
    run = RunDir(crashed_run(tmp_path / "run", eight_episodes(), monkeypatch))
    manifest = run.manifest()
    entry = manifest["checkpoints"][-1]
    checkpoint = run.checkpoint(entry["name"])
    np.savez(checkpoint.arrays_file, a0=np.array([{"x": 1}], dtype=object))
    entry["files"]["state.npz"] = sha256(checkpoint.arrays_file)
    run.write_manifest(manifest)
    with pytest.raises(CheckpointError, match=r"unreadable state.*allow_pickle=False"):
        resume(run.path)
    (checkpoint.path / "state.pkl").write_bytes(pickle.dumps({"legacy": True}))
    entry["files"] = {"model.zip": entry["files"]["model.zip"], "state.pkl": sha256(checkpoint.path / "state.pkl")}
    run.write_manifest(manifest)
    with pytest.raises(CheckpointError, match="older uav-marl \\(pickled state\\)"):
        resume(run.path)


def test_the_state_codec_keeps_aliasing_and_generators_and_refuses_foreign_names():
    shared = [1.0, np.float32(2.5)]
    generator = np.random.default_rng(7)
    state = {"a": shared, "b": shared, 3: (np.arange(4), -0.0, float("nan")), "rng": generator,
             "config": make_config(wind="gust"), "empty": np.zeros((0, 2))}
    data, arrays = encode_state(state)
    out = decode_state(json.loads(json.dumps(data)), arrays)
    assert out["a"] is out["b"] and out["a"] == shared and isinstance(out["a"][1], np.float32)
    assert np.array_equal(out[3][0], np.arange(4)) and np.isnan(out[3][2]) and str(out[3][1]) == "-0.0"
    assert out["rng"].random() == generator.random() and out["config"] == make_config(wind="gust")
    assert out["empty"].shape == (0, 2)
    with pytest.raises(TypeError, match="without pickle"):
        encode_state({"f": shutil.rmtree})
    for name in ("os:system", "subprocess:Popen", "uav_marl.not_a_module:X"):
        with pytest.raises(CheckpointError, match="not a loaded uav_marl name"):
            decode_state({"$t": "object", "id": 0, "class": name, "d": {}}, {})


# --- evaluate and report cannot mislabel --------------------------------------------------------------


@pytest.fixture(scope="module")
def twin_runs(tmp_path_factory):
    """Two different runs whose folders have the same name."""
    root = tmp_path_factory.mktemp("twins")
    return [train(make_train_config("smoke", run__seed=seed), root / side / "td3")
            for seed, side in ((0, "left"), (1, "right"))]


@pytest.mark.slow
def test_evaluate_gives_every_policy_one_unique_label(tmp_path, twin_runs, capsys, monkeypatch):
    left, right = map(str, twin_runs)
    assert main(["evaluate", left, right, "--out", str(tmp_path / "e")]) == 2
    assert "two targets would both be labelled 'td3'" in capsys.readouterr().err
    static_run = tmp_path / "static"
    shutil.copytree(left, static_run)
    assert main(["evaluate", str(static_run), "--out", str(tmp_path / "e")]) == 2
    assert "would be labelled 'static', a controller's name" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "static", "--out", str(tmp_path / "e")]) == 2
    assert "names a controller and a run directory here" in capsys.readouterr().err
    out = tmp_path / "evaluation"
    assert main(["evaluate", f"a={left}", f"b={right}", "static=static", "own_static=./static", "--out", str(out),
                 "--episodes", "1", "--scenarios", "eval-a", "--no-sweep"]) == 0
    info = EvaluationDir(out).info()
    assert info["labels"] == ["a", "b", "static", "own_static"]
    assert {label: source["model_sha256"] for label, source in info["runs"].items()} == {
        "a": sha256(RunDir(left).final_model), "b": sha256(RunDir(right).final_model),
        "own_static": sha256(RunDir(static_run).final_model)}
    episodes = pd.read_csv(EvaluationDir(out).episodes_csv)
    assert episodes.groupby("policy").size().to_dict() == {"a": 1, "b": 1, "static": 1, "own_static": 1}


@pytest.mark.slow
def test_report_refuses_an_evaluation_of_other_runs(tmp_path, twin_runs, capsys):
    left, right = tmp_path / "left", twin_runs[1]
    shutil.copytree(twin_runs[0], left)
    out = tmp_path / "evaluation"
    assert main(["evaluate", f"left={left}", "static", "--out", str(out), "--episodes", "1", "--sweep-speeds", "0",
                 "6", "--sweep-episodes", "1"]) == 0
    capsys.readouterr()
    assert main(["report", "--evaluation", str(out), "--runs", str(right), "--out", str(tmp_path / "r")]) == 2
    assert "did not evaluate the run" in capsys.readouterr().err
    assert main(["report", "--evaluation", str(out), "--runs", str(left), str(left), "--out",
                 str(tmp_path / "r")]) == 2
    assert "given more than once" in capsys.readouterr().err
    report = report_from_folders(out, [left], tmp_path / "r")
    assert "Run `left` (left)" in report.read_text()
    resume(left, run__episodes=6)  # the run moves on: its model is no longer the evaluated one
    with pytest.raises(ConfigError, match="did not evaluate the run"):
        report_from_folders(out, [left], tmp_path / "r")


def test_evaluations_refuse_repeated_scenarios_and_bad_labels(tmp_path):
    config = make_config()
    static = make_controller("static", config)
    with pytest.raises(ConfigError, match="eval-a given more than once"):
        run_evaluation({"static": static}, config, {}, tmp_path / "e", scenarios=("eval-a", "eval-b", "eval-a"))
    with pytest.raises(ConfigError, match="policy label 'x/y'"):
        run_evaluation({"x/y": static}, config, {}, tmp_path / "e")
    assert not (tmp_path / "e").exists()


# --- umask --------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_run_directory_files_honour_the_umask(tmp_path, umask):
    previous = os.umask(umask)
    try:
        run = RunDir(train(make_train_config("smoke"), tmp_path / "run"))
        with run.lock("checking the holder record"):
            files = [run.config_file, run.manifest_file, run.train_csv, run.final_model, run.lock_file,
                     run.lock_info_file]
            entry = run.manifest()["checkpoints"][-1]
            files += [run.checkpoint(entry["name"]).path / name for name in entry["files"]]
            modes = {path.name: stat.S_IMODE(path.stat().st_mode) for path in files}
    finally:
        os.umask(previous)
    assert modes == {name: 0o666 & ~umask for name in modes}


# --- the wind-resilience figure -----------------------------------------------------------------------


def test_wind_resilience_is_plotted_relative_to_hover_oracle():
    config = make_config()
    policies = {name: make_controller(name, config) for name in ("static", "hover_oracle", "aoa_follow")}
    sweep = wind_sweep(policies, config, speeds=(0.0, 8.0), scenarios=("eval-a",), episodes=2)
    relative = relative_sweep(sweep)
    assert set(relative["policy"]) == {"static", "aoa_follow"} and len(relative) == 2 * 2 * 2
    keys = ["wind_speed", "scenario", "episode"]
    reference = sweep[sweep["policy"] == "hover_oracle"].set_index(keys)["r_fair"]
    for _, row in relative.iterrows():
        own = sweep[(sweep["policy"] == row["policy"])].set_index(keys)["r_fair"]
        key = (row["wind_speed"], row["scenario"], row["episode"])
        assert row["r_fair_vs_reference"] == own[key] - reference[key]
    # static sits ~40 below the rest: it gets an axis of its own, so aoa_follow is not flattened onto zero
    shared, alone = sweep_figure(sweep).axes
    assert shared.get_title() == "Wind resilience relative to hover_oracle"
    assert [line.get_label() for line in shared.get_lines()] == ["aoa_follow", "hover_oracle (reference)"]
    assert [line.get_label() for line in alone.get_lines()] == ["static", "hover_oracle (reference)"]
    by_policy = relative.groupby("policy")["r_fair_vs_reference"]
    low, high = shared.get_ylim()
    assert by_policy.max()["static"] < low <= by_policy.min()["aoa_follow"] <= by_policy.max()["aoa_follow"] <= high
    assert high - low < abs(by_policy.mean()["static"]) / 10
    assert alone.get_ylim()[0] <= by_policy.min()["static"]
    assert len(sweep_figure(sweep[sweep["policy"] != "static"]).axes) == 1
    absolute = sweep_figure(sweep[sweep["policy"] != "hover_oracle"]).axes
    assert absolute[0].get_title() == "Wind resilience" and len(absolute) == 2


def test_the_lock_refuses_at_once_and_records_its_holder(tmp_path):
    run = RunDir(tmp_path / "run")
    with run.lock("first"):
        started = time.monotonic()
        with pytest.raises(RunLockedError), run.lock("second"):
            pass
        assert time.monotonic() - started < 5.0  # refused at once, not after a wait
        assert run.lock_holder().command == "first"
