"""Every half-state said aloud (issue 26, point 4), reproduced as the red team ran it: a smoke run
killed after its first checkpoint is evaluated and reported. The console, summary.md, the
report's table and its run note say "latest checkpoint, episode 2 of 4"; nothing claims the
run's 4 episodes. A finished run carries no such note."""

from __future__ import annotations

import pytest

from uav_marl.cli import main
from uav_marl.evaluation_dir import EvaluationDir, training_note
from uav_marl.train.config import make_train_config
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer, train


class Killed(Exception):
    """Stands for a kill -9 right after a checkpoint."""


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A smoke run killed after its first checkpoint (episode 2 of 4), and a finished one."""
    root = tmp_path_factory.mktemp("unfinished")
    original = Trainer.checkpoint

    def checkpoint_then_die(self, *args):
        original(self, *args)
        raise Killed

    Trainer.checkpoint = checkpoint_then_die
    try:
        with pytest.raises(Killed):
            train(make_train_config("smoke"), root / "killed")
    finally:
        Trainer.checkpoint = original
    train(make_train_config("smoke", run__seed=1), root / "finished")
    return root


def test_a_killed_run_is_evaluated_and_reported_as_unfinished(runs, tmp_path, capsys):
    killed = RunDir(runs / "killed")
    assert not killed.finished() and killed.manifest()["progress"]["episodes"] == 2
    out = tmp_path / "evaluation"
    assert main(["evaluate", str(killed.path), str(runs / "finished"), "static", "--out", str(out), "--episodes", "1",
                 "--no-sweep", "--scenarios", "eval-a"]) == 0
    captured = capsys.readouterr()
    assert [line for line in captured.err.splitlines() if "has not finished" in line] == [
        "uav-marl: run killed: latest checkpoint, episode 2 of 4 (its training has not finished)"]
    rows = {line.split("|")[1].strip() for line in EvaluationDir(out).summary_md.read_text().splitlines()[2:]}
    assert rows == {"killed (latest checkpoint, episode 2 of 4)", "finished", "static"}
    assert "killed (latest checkpoint, episode 2 of 4)" in captured.out  # the table printed on the console
    recorded = EvaluationDir(out).info()["runs"]
    assert recorded["killed"]["trained_sha256"] == recorded["killed"]["model_sha256"]  # a checkpoint is itself
    assert recorded["killed"] | {"run": "", "model_sha256": "", "trained_sha256": ""} == {
        "run": "", "model": "checkpoints/ckpt_000000002/model.zip", "model_sha256": "", "trained_sha256": "",
        "episodes": 2, "planned_episodes": 4, "finished": False}
    assert training_note(recorded["finished"]) is None and recorded["finished"]["episodes"] == 4

    report = tmp_path / "report"
    assert main(["report", "--evaluation", str(out), "--runs", str(killed.path), str(runs / "finished"),
                 "--out", str(report)]) == 0
    text = (report / "report.md").read_text()
    killed_note = next(line for line in text.splitlines() if line.startswith("Run `killed`"))
    assert "2 of 4 episodes of 16 steps (unfinished: the model of its latest checkpoint)" in killed_note
    assert "4 episodes" not in killed_note.replace("of 4 episodes", "")
    finished_note = next(line for line in text.splitlines() if line.startswith("Run `finished`"))
    assert "4 episodes of 16 steps," in finished_note and "unfinished" not in finished_note
    table = (report / "comparison.md").read_text()
    assert "| killed (latest checkpoint, episode 2 of 4) |" in table and "| finished |" in table

