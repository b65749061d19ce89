"""The red team's remaining cases (issue 26, point 5), each reproduced as it was run: a file or an
option that once gave a traceback or was silently accepted is now a one-line error (exit code 2
on the CLI, a ConfigError or TypeError in Python), or correct behaviour."""

from __future__ import annotations

import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from uav_marl import ConfigError, cli, evaluation, make_config
from uav_marl.cli import main
from uav_marl.controllers import make_controller
from uav_marl.core.world import World
from uav_marl.env import parallel_env
from uav_marl.study.spec import spec_from_dict
from uav_marl.tables import markdown_table
from uav_marl.train.config import make_train_config
from uav_marl.train.rundir import sha256
from uav_marl.train.runner import train


def one_line_exit_2(argv: list[str], capsys) -> str:
    """The one error line of a command that exits 2 (a progress bar before it aside)."""
    code = main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "%|" not in line]
    assert code == 2 and len(err) == 1 and err[0].startswith("uav-marl: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """A finished smoke run (TD3, 4 episodes, checkpoints at 2 and 4), copied by the tests that damage it."""
    return train(make_train_config("smoke"), tmp_path_factory.mktemp("red_team") / "run")


@pytest.fixture(scope="module")
def static_evaluation(tmp_path_factory) -> Path:
    """An evaluation of the static controller (one episode of eval-a, no sweep)."""
    out = tmp_path_factory.mktemp("red_team_evaluation") / "evaluation"
    assert main(["evaluate", "static", "--out", str(out), "--episodes", "1", "--no-sweep",
                 "--scenarios", "eval-a"]) == 0
    return out


def copy_run(smoke_run: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(smoke_run, tmp_path / "run", symlinks=True))


def error_line(argv: list[str], capsys) -> str:
    """The one error line of a command that exits 2 (its progress and info lines aside)."""
    code = main(argv)
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("uav-marl: error: ")]
    assert code == 2 and len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


class Planted:
    """A pickle payload: whatever unpickles it creates the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return Path.touch, (self.marker,)


def forged(kind: str, marker: Path) -> bytes:
    """Random bytes, a pickle payload, or an .npz of object arrays (a pickle inside)."""
    if kind == "random":
        return np.random.default_rng(0).bytes(4096)
    if kind == "pickle":
        return pickle.dumps(Planted(marker))
    buffer = io.BytesIO()
    np.savez(buffer, pos=np.array([Planted(marker)], dtype=object), full=False)
    return buffer.getvalue()


FORGERIES = ["random", "pickle", "object-arrays"]


def test_make_config_on_a_binary_file_is_a_config_error(tmp_path):
    path = tmp_path / "picture.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(ConfigError, match="not a text file"):
        make_config(path)


@pytest.mark.parametrize(("name", "text"), [
    ("twice.yaml", "wind:\n  gust: true\nwind:\n  gust: false\n"),
    ("twice.json", '{"wind": {"gust": true}, "wind": {"gust": false}}'),
])
def test_a_key_given_twice_in_a_preset_file_is_an_error(tmp_path, name, text, capsys):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ConfigError, match="wind given twice"):
        make_config(path)
    train_preset = tmp_path / f"train_{name}"
    train_preset.write_text(text.replace("wind", "run").replace("gust", "progress"))
    assert "run given twice" in one_line_exit_2(["train", "--preset", str(train_preset)], capsys)


def test_boolean_actions_are_refused_on_every_face():
    env = parallel_env()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"uav_0: action .* is not numeric"):
        env.step({agent: np.array([True, False]) for agent in env.agents})
    world = World(make_config(), batch_size=1)
    world.reset(seed=0)
    with pytest.raises(TypeError, match="booleans are refused"):
        world.step(np.ones((1, 3, 2), dtype=bool))


def test_a_bar_in_a_label_stays_inside_its_cell(tmp_path):
    table = markdown_table([{"policy": "a|b", "r_fair": 1.0}]).splitlines()
    assert table[2] == "| a\\|b | 1 |"
    assert main(["evaluate", "a|b=static", "--out", str(tmp_path / "eval"), "--episodes", "1", "--no-sweep",
                 "--scenarios", "eval-a"]) == 0
    rows = [line for line in (tmp_path / "eval" / "summary.md").read_text().splitlines() if line.startswith("|")]
    cells = [len(line.replace("\\|", "").split("|")) for line in rows]
    assert len(set(cells)) == 1 and any("a\\|b" in line for line in rows)


@pytest.mark.parametrize("where", ["overrides", "arm"])
def test_a_seed_in_a_study_arm_is_refused(where):
    spec = {"name": "s", "train_preset": "smoke", "seeds": [0, 1], "arms": {"td3": {"run": {"algo": "td3"}}}}
    if where == "overrides":
        spec["overrides"] = {"run": {"seed": 7}}
    else:
        spec["arms"]["td3"]["run"]["seed"] = 7
    with pytest.raises(ConfigError, match="seeds come from 'seeds'"):
        spec_from_dict(spec)


@pytest.mark.parametrize("value", ["0", "-2"])
def test_study_run_with_no_trials_at_once_leaves_nothing(tmp_path, value, capsys):
    out = tmp_path / "study"
    assert "--max-concurrent must be at least 1" in one_line_exit_2(
        ["study", "run", "smoke", "--out", str(out), "--max-concurrent", value], capsys)
    assert not out.exists()


def test_study_run_into_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "a_file"
    path.write_text("notes\n")
    assert "is a file" in one_line_exit_2(["study", "run", "smoke", "--out", str(path)], capsys)
    assert path.read_text() == "notes\n"


def test_study_report_before_any_trial_finished(tmp_path, capsys):
    study = tmp_path / "study"
    study.mkdir()
    spec = {"name": "smoke", "train_preset": "smoke", "seeds": [0], "arms": {"td3": {"run": {"algo": "td3"}}}}
    (study / "study.yaml").write_text(yaml.safe_dump(spec))
    (study / "engine.json").write_text(json.dumps({"storage": None, "address": None, "reused": {}}))
    assert "no trial has finished yet" in one_line_exit_2(["study", "report", str(study)], capsys)


@pytest.mark.parametrize("run_dir", ["/proc/uav-marl-run", "/sys/uav-marl-run", "/proc/self/uav-marl-run"])
def test_a_run_dir_under_proc_or_sys_is_one_line(run_dir, capsys):
    if not Path(run_dir).parent.is_dir():
        pytest.skip(f"no {Path(run_dir).parent} here")
    line = one_line_exit_2(["train", "--preset", "smoke", "--run-dir", run_dir], capsys)
    assert f"{run_dir}: cannot be created" in line and "writable file system" in line


@pytest.mark.parametrize("kind", ["directory", "symlink"])
def test_a_run_lock_that_is_not_a_plain_file_is_refused_and_left_alone(smoke_run, tmp_path, kind, capsys):
    run = copy_run(smoke_run, tmp_path)
    lock = run / "run.lock"
    lock.unlink(missing_ok=True)
    if kind == "directory":
        lock.mkdir()
        (lock / "kept.txt").write_text("someone's\n")
    else:
        lock.symlink_to(tmp_path / "nowhere" / "lock")  # dangling
    manifest = (run / "manifest.json").read_bytes()
    line = one_line_exit_2(["train", "--resume", str(run), "--run.episodes", "6"], capsys)
    assert f"run.lock: is a {kind}, not the run's lock file" in line and "remove it" in line
    assert (run / "manifest.json").read_bytes() == manifest
    if kind == "directory":
        assert (lock / "kept.txt").read_text() == "someone's\n"
    else:
        assert lock.is_symlink() and not (tmp_path / "nowhere").exists()
    fresh = tmp_path / "fresh"  # a new run into a folder holding only such a run.lock: the same line
    fresh.mkdir()
    if kind == "directory":
        (fresh / "run.lock").mkdir()
    else:
        (fresh / "run.lock").symlink_to(tmp_path / "nowhere")
    assert "not the run's lock file" in one_line_exit_2(["train", "--preset", "smoke", "--run-dir", str(fresh)], capsys)


UNWRITABLE = [("/proc/uav-marl-out", "cannot be written"), ("/sys/uav-marl-out", "cannot be written"),
              ("{tmp}/a_file/out", "a_file: is a file, so"), ("{tmp}/dangling/out", "dangling: is a dangling symlink")]


@pytest.mark.parametrize(("out", "expected"), UNWRITABLE, ids=["proc", "sys", "under-a-file", "under-a-dangling-link"])
def test_an_unwritable_out_is_refused_before_any_work(out, expected, static_evaluation, tmp_path, monkeypatch,
                                                       capsys):
    out = out.format(tmp=tmp_path)
    if not Path(out).parent.is_dir() and not out.startswith(str(tmp_path)):
        pytest.skip(f"no {Path(out).parent} here")
    (tmp_path / "a_file").write_text("notes\n")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")

    def no_work(*args, **kwargs):
        raise AssertionError("the evaluation started before --out was checked")

    monkeypatch.setattr(cli, "resolve_policies", no_work)
    monkeypatch.setattr(evaluation, "run_episodes", no_work)
    line = one_line_exit_2(["evaluate", "static", "--out", out], capsys)
    assert expected in line and "choose another --out" in line
    with pytest.raises(ConfigError, match=expected):
        evaluation.run_evaluation({"static": make_controller("static", make_config())}, make_config(), {}, out)
    assert expected in one_line_exit_2(["report", "--evaluation", str(static_evaluation), "--out", out],
                                       capsys)
    assert (tmp_path / "a_file").read_text() == "notes\n" and not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("kind", FORGERIES)
def test_a_forged_trajectories_file_is_refused_and_never_unpickled(kind, static_evaluation, tmp_path, capsys):
    folder = Path(shutil.copytree(static_evaluation, tmp_path / "evaluation"))
    marker = tmp_path / "payload_ran"
    path = folder / "trajectories.npz"
    path.write_bytes(forged(kind, marker))
    info = json.loads((folder / "evaluation.json").read_text())
    info["files"]["trajectories.npz"] = sha256(path)  # as the red team did: its checksum recorded too
    (folder / "evaluation.json").write_text(json.dumps(info))
    line = error_line(["report", "--evaluation", str(folder), "--out", str(tmp_path / "report")], capsys)
    assert f"{path}: not a trajectories file that uav-marl evaluate wrote" in line and "evaluate again" in line
    assert "allow_pickle" not in line and not marker.exists()


@pytest.mark.parametrize("kind", [*FORGERIES, "other-shapes"])
def test_a_forged_replay_buffer_is_refused_and_never_unpickled(kind, smoke_run, tmp_path, capsys):
    run = copy_run(smoke_run, tmp_path)
    marker = tmp_path / "payload_ran"
    path = run / "checkpoints" / "ckpt_000000004" / "replay_buffer.npz"
    if kind == "other-shapes":
        buffer = io.BytesIO()
        np.savez(buffer, pos=3, full=False, observations=np.zeros((3, 7, 5)))
        path.write_bytes(buffer.getvalue())
    else:
        path.write_bytes(forged(kind, marker))
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["checkpoints"][-1]["files"]["replay_buffer.npz"] = sha256(path)  # the checksum forged too
    (run / "manifest.json").write_text(json.dumps(manifest))
    line = error_line(["train", "--resume", str(run), "--run.episodes", "6"], capsys)
    assert f"{path}: not a replay buffer this project wrote" in line, line
    assert ("observations of shape (3, 7, 5)" in line) == (kind == "other-shapes")
    assert "allow_pickle" not in line and not marker.exists()


def test_a_resume_refused_on_load_leaves_a_finished_run_as_it_was(smoke_run, tmp_path, capsys):
    run = copy_run(smoke_run, tmp_path)
    path = run / "checkpoints" / "ckpt_000000004" / "replay_buffer.npz"
    path.write_bytes(forged("random", tmp_path / "payload_ran"))
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["checkpoints"][-1]["files"]["replay_buffer.npz"] = sha256(path)
    (run / "manifest.json").write_text(json.dumps(manifest))
    before = {name: (run / name).read_bytes() for name in ("manifest.json", "config.yaml")}
    assert json.loads(before["manifest.json"])["finished"]
    line = error_line(["train", "--resume", str(run), "--run.episodes", "6"], capsys)
    assert "not a replay buffer this project wrote" in line
    assert {name: (run / name).read_bytes() for name in before} == before  # still finished, still 4 episodes


@pytest.mark.parametrize("weights", ["pickled-object", "random"])
@pytest.mark.parametrize("model", ["final", "checkpoint"])
def test_weights_torch_refuses_are_not_a_checkpoint_of_ours(weights, model, smoke_run, tmp_path, capsys):
    run = copy_run(smoke_run, tmp_path)
    marker = tmp_path / "payload_ran"
    manifest = json.loads((run / "manifest.json").read_text())
    path = run / "final_model.zip" if model == "final" else run / "checkpoints" / "ckpt_000000004" / "model.zip"
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    if weights == "random":
        entries["policy.pth"] = np.random.default_rng(1).bytes(2048)
    else:
        payload = io.BytesIO()
        torch.save({"weights": Planted(marker)}, payload)
        entries["policy.pth"] = payload.getvalue()
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    if model == "final":
        manifest["final_model"]["sha256"] = sha256(path)
        argv = ["evaluate", str(run), "--out", str(tmp_path / "evaluation"), "--episodes", "1", "--no-sweep"]
    else:
        manifest["checkpoints"][-1]["files"]["model.zip"] = sha256(path)
        argv = ["train", "--resume", str(run), "--run.episodes", "6"]
    (run / "manifest.json").write_text(json.dumps(manifest))
    line = error_line(argv, capsys)
    assert f"{path}: not a checkpoint this project wrote" in line, line
    assert "weights_only" not in line and not marker.exists()
