"""Expected mistakes are one line on stderr and exit code 2 (CLI), or a one-line ConfigError
(Python API): missing, empty, binary, unreadable and malformed config files, paths that are
files or not runs, options out of range, warm-up beyond the run, a buffer smaller than the
batch, repeated targets and scenarios, a locked run directory, refused resume options."""

from __future__ import annotations

import contextlib
import os
import pathlib

import pytest

from uav_marl import ConfigError, make_config
from uav_marl.cli import COMMANDS, main
from uav_marl.controllers import make_controller
from uav_marl.evaluation import evaluate, run_episodes, run_evaluation, wind_sweep
from uav_marl.report import report_from_folders
from uav_marl.train.config import load_train_config, make_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import resume, train


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Files and folders the mistakes point at, and one finished run and one evaluation."""
    root = tmp_path_factory.mktemp("mistakes")
    (root / "empty.yaml").write_text("")
    (root / "comments.yaml").write_text("# nothing but a comment\n\n")
    (root / "binary.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    (root / "list.yaml").write_text("- run\n- td3\n")
    (root / "bad.yaml").write_text("run: {algo: td3\n")
    (root / "secret.yaml").write_text("run:\n  algo: td3\n")
    (root / "dir.yaml").mkdir()
    (root / "notes.txt").write_text("run: {}\n")
    (root / "a_file").write_text("not a directory\n")
    (root / "stuff").mkdir()
    (root / "stuff" / "thesis.tex").write_text("\\documentclass{article}\n")
    train(make_train_config("smoke"), root / "run")
    train(make_train_config("smoke", run__algo="ppo"), root / "ppo_run")
    assert main(["evaluate", "static", "--out", str(root / "evaluation"), "--episodes", "1", "--no-sweep",
                 "--scenarios", "eval-a"]) == 0
    return root


@contextlib.contextmanager
def locked(root):
    with RunDir(root / "run").lock("a test holding the lock"):
        yield


@contextlib.contextmanager
def unreadable(root):
    """`secret.yaml` raises PermissionError on read (chmod does not stop root, who runs CI here)."""
    original = pathlib.Path.read_bytes

    def read_bytes(self):
        if self.name == "secret.yaml":
            raise PermissionError(13, "Permission denied", str(self))
        return original(self)

    pathlib.Path.read_bytes = read_bytes
    try:
        yield
    finally:
        pathlib.Path.read_bytes = original


CLI_CASES = [
    # training and environment config files
    ("preset-missing", "train --preset {root}/missing.yaml", "no such training config"),
    ("preset-empty", "train --preset {root}/empty.yaml", "is empty"),
    ("preset-comments-only", "train --preset {root}/comments.yaml", "is empty"),
    ("preset-binary", "train --preset {root}/binary.yaml", "not a text file"),
    ("preset-directory", "train --preset {root}/dir.yaml", "is a directory"),
    ("preset-a-list", "train --preset {root}/list.yaml", "expected a mapping"),
    ("preset-bad-yaml", "train --preset {root}/bad.yaml", "not valid YAML"),
    ("preset-unreadable", "train --preset {root}/secret.yaml", "permission denied", unreadable),
    ("preset-unknown-type", "train --preset {root}/notes.txt", "allowed: paper, quick, smoke"),
    ("preset-unknown-name", "train --preset bogus", "allowed: paper, quick, smoke"),
    ("env-preset-missing", "train --env-preset {root}/missing.yaml", "no such environment config"),
    ("env-preset-empty", "train --env-preset {root}/empty.yaml", "is empty"),
    ("env-preset-unknown", "train --env-preset nowhere", "preset name"),
    # options out of range, inconsistent budgets
    ("episodes-0", "train --preset smoke --run.episodes 0", "run.episodes: got 0"),
    ("negative-seed", "train --preset smoke --seed -1", "run.seed: got -1"),
    ("eval-episodes-0", "train --preset smoke --run.eval-episodes 0", "run.eval_episodes: got 0"),
    ("learning-rate-not-a-number", "train --preset smoke --td3.learning-rate abc", "--td3.learning-rate"),
    ("unknown-algorithm", "train --preset smoke --run.algo sac", "allowed: td3, ppo"),
    ("warmup-beyond-the-run", "train --preset smoke --td3.warmup-steps 64", "td3.warmup_steps: got 64"),
    ("buffer-smaller-than-batch", "train --preset smoke --td3.buffer-size 16", "td3.buffer_size: got 16"),
    # run directories
    ("run-dir-is-a-file", "train --preset smoke --run-dir {root}/a_file", "is a file"),
    ("run-dir-holds-other-files", "train --preset smoke --run-dir {root}/stuff", "holds other files"),
    ("run-dir-holds-a-run", "train --preset smoke --run-dir {root}/run", "already holds a run"),
    ("run-dir-locked", "train --resume {root}/run --run.episodes 6", "is in use by process", locked),
    ("resume-missing", "train --resume {root}/nowhere", "no such run directory"),
    ("resume-a-file", "train --resume {root}/a_file", "is a file"),
    ("resume-not-a-run", "train --resume {root}/stuff", "not a run directory"),
    ("resume-with-preset", "train --resume {root}/run --preset smoke", "cannot be given with --resume"),
    ("resume-changes-the-seed", "train --resume {root}/run --seed 3", "cannot change run.seed"),
    ("resume-out-of-range", "train --resume {root}/run --td3.learning-rate 5", "td3.learning_rate: got 5"),
    # evaluate
    ("evaluate-unknown-target", "evaluate no_such_run_or_controller", "not a run directory or controller"),
    ("evaluate-a-file", "evaluate {root}/a_file", "is a file"),
    ("evaluate-not-a-run", "evaluate {root}/stuff", "not a run directory"),
    ("evaluate-target-twice", "evaluate static static", "given twice"),
    ("evaluate-run-twice", "evaluate {root}/run first={root}/run", "given twice"),
    ("evaluate-scenario-twice", "evaluate static --scenarios eval-a eval-a", "given more than once"),
    ("evaluate-unknown-scenario", "evaluate static --scenarios nowhere", "allowed: random, eval-a, eval-b"),
    ("evaluate-unknown-wind", "evaluate static --winds tornado", "--winds: got 'tornado'"),
    ("evaluate-episodes-0", "evaluate static --episodes 0", "--episodes: got 0"),
    ("evaluate-sweep-episodes-0", "evaluate static --sweep-episodes 0", "--sweep-episodes: got 0"),
    ("evaluate-negative-seed", "evaluate static --seed -1", "--seed: got -1"),
    ("evaluate-speed-twice", "evaluate static --sweep-speeds 2 2", "given more than once"),
    ("evaluate-negative-speed", "evaluate static --sweep-speeds -1", "finite speeds >= 0"),
    ("evaluate-out-is-a-file", "evaluate static --out {root}/a_file", "is a file"),
    ("evaluate-out-holds-other-files", "evaluate static --out {root}/stuff", "holds other files"),
    ("evaluate-label-with-slash", "evaluate a/b=static", "policy label"),
    ("evaluate-empty-label", "evaluate =static", "policy label"),
    ("evaluate-nothing-after-equals", "evaluate x=", "nothing after '='"),
    ("evaluate-env-preset-empty", "evaluate static --env-preset {root}/empty.yaml", "is empty"),
    # report
    ("report-missing-evaluation", "report --evaluation {root}/nowhere", "no such evaluation folder"),
    ("report-evaluation-is-a-file", "report --evaluation {root}/a_file", "is a file"),
    ("report-not-an-evaluation", "report --evaluation {root}/stuff", "not an evaluation folder"),
    ("report-run-not-a-run", "report --evaluation {root}/evaluation --runs {root}/stuff", "not a run directory"),
    ("report-run-not-evaluated", "report --evaluation {root}/evaluation --runs {root}/run", "did not evaluate the run"),
    ("report-out-is-a-file", "report --evaluation {root}/evaluation --out {root}/a_file", "is a file"),
    # animate, demo, bench
    ("animate-fps-0", "animate static --fps 0", "--fps: got 0"),
    ("animate-steps-0", "animate static --steps 0", "--steps: got 0"),
    ("animate-negative-seed", "animate static --seed -1", "--seed: got -1"),
    ("animate-unknown-type", "animate static --out {root}/episode.avi", "unknown animation type"),
    ("animate-unknown-scenario", "animate static --scenario nowhere", "allowed: random, eval-a, eval-b"),
    ("animate-unknown-target", "animate nothing_here", "not a run directory or controller"),
    ("demo-episodes-0", "demo --episodes 0", "--episodes: got 0"),
    ("demo-negative-seed", "demo --seed -1", "--seed: got -1"),
    ("demo-out-is-a-file", "demo --out {root}/a_file", "is a file"),
    ("demo-preset-empty", "demo --out {root}/demo --preset {root}/empty.yaml", "is empty"),
    ("bench-negative-limit", "bench --limit-minutes -1", "--limit-minutes: got -1"),
    ("bench-out-is-a-directory", "bench --out {root}/stuff", "is a directory"),
    # study (its other mistakes: tests/test_red_team_mistakes.py, tests/test_study.py)
    ("study-report-not-a-study", "study report {root}/stuff", "not a study directory"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_mistakes_are_one_line_and_exit_2(world, case, capsys):
    _, template, expected, *setup = case
    argv = template.format(root=world).split()
    with (setup[0](world) if setup else contextlib.nullcontext()):
        try:
            code = main(argv)
        except SystemExit as exit_info:  # tyro's parse errors exit, as tyro does
            code = exit_info.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("uav-marl: error: ") and expected in lines[0], lines[0]


def test_an_unreadable_file_as_a_non_root_user(world, capsys):
    if os.geteuid() == 0:
        pytest.skip("root reads every file; the monkeypatched case above covers it")
    path = world / "locked.yaml"
    path.write_text("run: {}\n")
    path.chmod(0)
    try:
        assert main(["train", "--preset", str(path)]) == 2
    finally:
        path.chmod(0o600)
    assert "permission denied" in capsys.readouterr().err


def _controller():
    return make_controller("static", make_config())


API_CASES = [
    ("train-config-missing", lambda r: make_train_config(r / "missing.yaml"), "no such training config"),
    ("train-config-empty", lambda r: make_train_config(r / "empty.yaml"), "is empty"),
    ("train-config-binary", lambda r: make_train_config(r / "binary.yaml"), "not a text file"),
    ("train-config-directory", lambda r: make_train_config(r / "dir.yaml"), "is a directory"),
    ("train-config-bad-yaml", lambda r: load_train_config(r / "bad.yaml"), "not valid YAML"),
    ("env-config-missing", lambda r: make_train_config("smoke", env=r / "missing.yaml"), "no such environment"),
    ("episodes-0", lambda r: make_train_config("smoke", run__episodes=0), "run.episodes: got 0"),
    ("warmup-beyond-the-run", lambda r: make_train_config("smoke", td3__warmup_steps=10**6), "td3.warmup_steps"),
    ("buffer-smaller-than-batch", lambda r: make_train_config("smoke", td3__buffer_size=8), "td3.buffer_size"),
    ("unknown-section", lambda r: make_train_config("smoke", tdd3__learning_rate=1e-3), "did you mean 'td3'"),
    ("unknown-field", lambda r: make_train_config("smoke", run__seeds=1), "did you mean 'seed'"),
    ("train-into-a-file", lambda r: train(make_train_config("smoke"), r / "a_file"), "is a file"),
    ("resume-missing", lambda r: resume(r / "nowhere"), "no such run directory"),
    ("resume-not-a-run", lambda r: resume(r / "stuff"), "not a run directory"),
    ("resume-changes-the-seed", lambda r: resume(r / "run", run__seed=3), "cannot change run.seed"),
    ("resume-fewer-episodes", lambda r: resume(r / "ppo_run", run__episodes=2), "already trained 4 episodes"),
    ("load-policy-not-a-run", lambda r: load_policy(r / "stuff"), "not a run directory"),
    ("run-config-missing", lambda r: RunDir(r / "stuff").config(), "no config.yaml"),
    ("label-with-slash", lambda r: evaluate({"a/b": _controller()}, make_config(), episodes=1), "policy label"),
    ("scenario-twice", lambda r: evaluate({"s": _controller()}, make_config(), ("eval-a", "eval-a"), episodes=1),
     "given more than once"),
    ("episodes-0-evaluate", lambda r: evaluate({"s": _controller()}, make_config(), episodes=0), "episodes: got 0"),
    ("episodes-0-roll-out", lambda r: run_episodes(_controller(), make_config(), "eval-a", 0), "episodes: got 0"),
    ("speed-twice", lambda r: wind_sweep({"s": _controller()}, make_config(), (2.0, 2.0)), "given more than once"),
    ("evaluation-out-is-a-file", lambda r: run_evaluation({"s": _controller()}, make_config(), {}, r / "a_file",
                                                          episodes=1), "is a file"),
    ("report-missing-evaluation", lambda r: report_from_folders(r / "nowhere", [], r / "report"), "no such"),
]


@pytest.mark.parametrize("case", API_CASES, ids=[c[0] for c in API_CASES])
def test_python_api_mistakes_are_one_line_config_errors(world, case):
    _, call, expected = case
    with pytest.raises(ConfigError) as info:
        call(world)
    message = str(info.value)
    assert "\n" not in message and expected in message, message


def test_every_command_has_its_mistakes_here():
    """A command added to `uav-marl` without a case above fails here, and no case names a command
    that does not exist."""
    assert {template.split()[0] for _, template, *_ in CLI_CASES} == set(COMMANDS)
