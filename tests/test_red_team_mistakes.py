"""The red team's remaining cases (issue 26, point 5), each reproduced as it was run: a file or an
option that once gave a traceback or was silently accepted is now a one-line error (exit code 2
on the CLI, a ConfigError or TypeError in Python), or correct behaviour."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from uav_marl import ConfigError, make_config
from uav_marl.cli import main
from uav_marl.core.world import World
from uav_marl.env import parallel_env
from uav_marl.study.spec import spec_from_dict
from uav_marl.tables import markdown_table


def one_line_exit_2(argv: list[str], capsys) -> str:
    """The one error line of a command that exits 2 (a progress bar before it aside)."""
    code = main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "%|" not in line]
    assert code == 2 and len(err) == 1 and err[0].startswith("uav-marl: error: "), err
    return err[0]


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
