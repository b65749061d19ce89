"""Controllers, evaluation, the report, the CLI and the demo."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from uav_marl import ConfigError, make_config
from uav_marl.analysis import at_edge, per_step
from uav_marl.cli import main
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.demo import run_demo
from uav_marl.evaluation import bootstrap_interval, evaluate, run_episodes, summarize
from uav_marl.report import DPI, FIGURE_SIZE
from uav_marl.train.config import make_train_config
from uav_marl.train.runner import train

ROOT = Path(__file__).resolve().parents[1]
POSITION_ORACLE_TOLERANCE = 0.5
"""R_fair the position oracle may fall below hover_oracle: it optimises the expected channel,
while the episodes it is scored on draw shadowing and fading."""


@pytest.fixture(scope="module")
def controller_results():
    config = make_config()  # the paper wind
    policies = {name: make_controller(name, config) for name in CONTROLLERS}
    frame = evaluate(policies, config, scenarios=("eval-a", "eval-b"), episodes=3)
    return frame.groupby(["policy", "scenario"])["r_fair"].mean()


@pytest.mark.parametrize("scenario", ["eval-a", "eval-b"])
def test_controllers_rank_as_expected_under_the_paper_wind(controller_results, scenario):
    r = controller_results.xs(scenario, level="scenario")
    assert r["hover_oracle"] > r["static"] + 20.0
    assert r["aoa_follow"] > r["static"] + 20.0
    assert r["position_oracle"] >= r["hover_oracle"] - POSITION_ORACLE_TOLERANCE


def test_static_drifts_with_the_wind_and_hover_cancels_it():
    config = make_config(wind="constant", wind__ramp_steps=0)
    _, [static] = run_episodes(make_controller("static", config), config, "eval-a", record=True)
    np.testing.assert_allclose(np.diff(static.uav_position[:5, 0], axis=0), [[6.5, 0.0]] * 4, atol=1e-9)
    _, [hover] = run_episodes(make_controller("hover_oracle", config), config, "eval-a", record=True)
    error = np.linalg.norm(hover.uav_position[60:] - hover.hotspot_centre[60:], axis=-1)
    assert error.max() < 1e-6


def test_evaluation_is_deterministic_and_intervals_contain_the_mean():
    config = make_config()
    policies = {"aoa_follow": make_controller("aoa_follow", config), "static": make_controller("static", config)}
    first = evaluate(policies, config, scenarios=("eval-a", "random"), winds=("paper", "gust"), episodes=4)
    second = evaluate(policies, config, scenarios=("eval-a", "random"), winds=("paper", "gust"), episodes=4)
    pd.testing.assert_frame_equal(first, second)
    assert len(first) == 2 * 2 * 2 * 4
    summary = summarize(first)
    for metric in ("reward", "r_fair", "sum_throughput_mbps", "rate_p5_mbps", "service_availability",
                   "hotspot_distance_m"):
        assert (summary[f"{metric}_low"] <= summary[metric]).all()
        assert (summary[metric] <= summary[f"{metric}_high"]).all()
    assert bootstrap_interval(np.array([3.0])) == (3.0, 3.0)
    low, high = bootstrap_interval(np.random.default_rng(0).normal(5, 1, 400))
    assert low < 5 < high and high - low < 0.4


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return [train(make_train_config("smoke", run__algo=algo), root / algo) for algo in ("td3", "ppo")]


def png_ok(path, size=None):
    image = imread(path)
    if size is not None:
        assert image.shape[:2] == (size[1], size[0]), path
    assert image[..., :3].std() > 0.01, f"{path} looks blank"


def edge_share_example():
    spec = importlib.util.spec_from_file_location("edge_share", ROOT / "examples" / "edge_share.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example


def test_edge_share_parking_reference_holds_the_chosen_uavs_on_the_long_edge():
    config = make_config()
    _, (trajectory,) = run_episodes(edge_share_example().ParkedHover(config, (0, 2)), config, "eval-a", record=True)
    late, centre = trajectory.uav_position[64:], trajectory.hotspot_centre[64:]  # after the fly-in
    on_edge = at_edge(late, config).mean(axis=0)
    assert on_edge[0] > 0.95 and on_edge[2] > 0.95 and on_edge[1] == 0  # the gust may push one off a step
    assert np.array_equal(np.sign(late[:, [0, 2], 1]), np.sign(centre[:, [0, 2], 1]))  # its hotspot's side
    assert np.median(np.abs(late[:, [0, 2], 0] - centre[:, [0, 2], 0])) < 1.0  # keeping pace along x
    assert np.median(np.linalg.norm(late[:, 1] - centre[:, 1], axis=-1)) < 1.0  # UAV 1 hovers on its centre


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # a run never on station is nan, said without a warning
def test_edge_share_example_tables_every_finished_run(smoke_runs, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["edge_share.py", *map(str, smoke_runs), "--from-step", "0", "--parked", "2"])
    edge_share_example().main()
    table = capsys.readouterr().out
    assert "| hover_oracle | " in table and "0% / 0% / 0%" in table
    assert "| hover_oracle, UAV 2 parked | " in table  # what it does: the test above (these runs' episodes are short)
    for run in smoke_runs:
        assert f"| {run.name} | " in table


def test_edge_share_example_reads_parked_uavs_and_names_bad_ones():
    example = edge_share_example()
    assert example.uav_list("2,0,2") == (0, 2)
    with pytest.raises(argparse.ArgumentTypeError, match="got 'a,1'; allowed: UAV indices"):
        example.uav_list("a,1")


@pytest.mark.slow
def test_cli_evaluate_and_report_write_every_figure_and_the_table(tmp_path, smoke_runs):
    out = tmp_path / "evaluation"
    code = main(["evaluate", *map(str, smoke_runs), "static", "hover_oracle", "--out", str(out), "--episodes", "2",
                 "--sweep-speeds", "0", "6", "12", "--sweep-episodes", "1"])
    assert code == 0
    for name in ("episodes.csv", "summary.csv", "summary.md", "sweep.csv", "trajectories.npz", "evaluation.json"):
        assert (out / name).is_file(), name
    info = json.loads((out / "evaluation.json").read_text())
    assert info["algorithms"] == {"td3": "td3", "ppo": "ppo"}
    report_dir = tmp_path / "report"
    assert main(["report", "--evaluation", str(out), "--runs", *map(str, smoke_runs), "--out", str(report_dir)]) == 0
    full = (int(FIGURE_SIZE[0] * DPI), int(FIGURE_SIZE[1] * DPI))
    for name in ("fig1_wind_profiles.png", "fig2_training.png", "wind_resilience.png"):
        png_ok(report_dir / name, full)
    for name in ("trajectories_eval-a.png", "trajectories_eval-b.png"):
        png_ok(report_dir / name, (int(2.6 * DPI * 4), int(3.6 * DPI)))
    table = (report_dir / "comparison.md").read_text()
    for policy in ("td3", "ppo", "static", "hover_oracle"):
        assert f"| {policy} |" in table
    assert "~22 / ~0.65" in table and "~16 / -" in table
    report = (report_dir / "report.md").read_text()
    assert "![fig2_training.png](fig2_training.png)" in report
    lines = {line.split("`")[1]: line for line in report.splitlines() if line.startswith("Run `")}
    assert "seed 0, warm-up 32 transitions of uniform actions," in lines["td3"] and "warm-up" not in lines["ppo"]


def test_cli_refuses_bad_input_clearly(tmp_path, capsys):
    assert main(["evaluate", "no_such_run_or_controller", "--out", str(tmp_path)]) == 2
    assert "not a run directory or controller" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:  # tyro reports the field's error and exits with 2
        main(["train", "--preset", "smoke", "--td3.learning-rate", "-1", "--run-dir", str(tmp_path / "r")])
    assert exit_info.value.code == 2
    assert "td3.learning_rate: got -1" in capsys.readouterr().err
    assert main(["frobnicate"]) == 2


@pytest.mark.slow
def test_demo_runs_end_to_end_and_reproduces(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = run_demo("one", preset="smoke", seed=3, episodes=1)  # a relative folder, as `make demo` gives
    assert "(../study/report/report.md)" in first.read_text()
    first = first.resolve()
    assert first.name == "report.md" and first.is_file()
    run_demo(tmp_path / "two", preset="smoke", seed=3, episodes=1)
    for name in ("episodes.csv", "sweep.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "one" / "evaluation" / name),
                                      pd.read_csv(tmp_path / "two" / "evaluation" / name))
    assert (tmp_path / "one" / "report" / "comparison.md").read_text() == \
        (tmp_path / "two" / "report" / "comparison.md").read_text()
    again = run_demo(tmp_path / "one", preset="smoke", seed=3, episodes=1)  # finished runs are reused
    assert again == first


def test_hover_oracle_is_exact_under_the_drag_coupling():
    # r_max large enough that the command never saturates when the hotspot turns round
    config = make_config(wind="constant", uavs__wind_coupling="drag", uavs__r_max=1000.0)
    _, [hover] = run_episodes(make_controller("hover_oracle", config), config, "eval-a", record=True)
    error = np.linalg.norm(hover.uav_position[80:] - hover.hotspot_centre[80:], axis=-1)
    assert error.max() < 1e-6
    with pytest.raises(ConfigError, match="kinematic wind coupling only"):
        make_controller("position_oracle", config)


def test_static_commands_no_move_in_either_action_mapping():
    for mapping in ("polar", "cartesian", "disc"):
        config = make_config(wind="none", uavs__action_mapping=mapping)
        _, [static] = run_episodes(make_controller("static", config), config, "eval-b", record=True)
        assert np.array_equal(static.uav_position[0], static.uav_position[-1])


class PushNorth:
    """Full speed in +y, whatever it sees: every UAV ends up pressed against y_max."""

    def reset(self, world):
        pass

    def act(self, step):
        return np.broadcast_to([0.0, 1.0], (*step.observation.shape[:2], 2)).copy()


def test_per_step_marks_a_uav_parked_at_the_area_edge():
    config = make_config()
    _, [north] = run_episodes(PushNorth(), config, "eval-a", record=True)
    _, [hover] = run_episodes(make_controller("hover_oracle", config), config, "eval-a", record=True)
    assert (per_step(north, config).groupby("uav")["at_edge"].mean() > 0.7).all()
    assert (per_step(hover, config)["at_edge"] == 0.0).all()
