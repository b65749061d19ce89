"""The BenchMARL task: its parameters are the project's config, its critics read the global state,
and the shipped MAPPO example trains end to end (tiny: 2 iterations of 4 worlds x 16 steps)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("benchmarl", reason="needs the marl extra (see the Makefile's install lines)")

import torch

from uav_marl.benchmarl import BENCHMARL_ALGORITHMS, UAVTask, algorithm_config, uav_task
from uav_marl.config import ConfigError, make_config
from uav_marl.torchrl import GROUP, UAVTorchRLEnv

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "benchmarl_mappo.py"


pytestmark = pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated:DeprecationWarning")


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("benchmarl_mappo", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # BenchMARL pickles the example's callback into its run folder
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_task_parameters_are_the_project_config():
    task = uav_task(wind="gust", channel="uma_av", gps_denied=True, max_steps=32,
                    overrides={"channel.fading_sampler": "trace"})
    assert task.env_config == make_config(wind="gust", channel__model="uma_av", max_cycles=32,
                                          observation__position_source="dead_reckoning",
                                          channel__fading_sampler="trace")
    assert task.config["wind"] == "gust" and task.max_steps(None) == 32
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=4, device="cpu")()
    assert isinstance(env, UAVTorchRLEnv) and env.batch_size == torch.Size([3]) and env.config == task.env_config
    assert uav_task().env_config == make_config()  # the defaults are the paper's


def test_bad_parameters_and_algorithms_are_named():
    with pytest.raises(ConfigError, match=r"unknown \['gps'\]; allowed: .*gps_denied"):
        UAVTask(config={"gps": True})
    with pytest.raises(ConfigError, match="wind: unknown preset 'gusts'"):
        uav_task(wind="gusts")
    with pytest.raises(ConfigError, match="seeding: got 'shared'; allowed: batch, per_world"):
        uav_task(seeding="shared")
    with pytest.raises(ConfigError, match=r"algo: got 'mapo'; allowed: .*did you mean 'mappo'"):
        algorithm_config("mapo")
    assert {"mappo", "ippo", "maddpg", "iddpg", "masac", "isac"} <= set(BENCHMARL_ALGORITHMS)
    assert "qmix" not in BENCHMARL_ALGORITHMS  # discrete actions only
    with pytest.raises(ConfigError, match="continuous actions only"):
        uav_task().get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_specs_give_actors_observations_and_critics_the_state():
    task = uav_task(max_steps=8)
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert list(task.observation_spec(env).keys(True, True)) == [(GROUP, "observation")]
    assert task.observation_spec(env)[GROUP, "observation"].shape == (3, 12)
    assert sorted(task.info_spec(env)[GROUP, "info"].keys()) == ["fair_share", "r_fair", "sum_throughput_mbps"]
    assert task.state_spec(env)["state"].shape == (8 * 3 + 3,)
    assert task.action_spec(env)[GROUP, "action"].shape == (3, 2) and task.group_map(env) == env.group_map


def test_mappo_critic_reads_the_state(example, one_thread, tmp_path):
    experiment = example.make_experiment(64, 4, tmp_path, episode_steps=16, wind="gust", gps_denied=True)
    loss = experiment.losses[GROUP]
    assert loss.critic_network.in_keys == ["state"] and loss.actor_network.in_keys == [(GROUP, "observation")]
    assert experiment.test_env.config == uav_task(max_steps=16, wind="gust", gps_denied=True).env_config


@pytest.mark.slow
def test_mappo_example_trains_and_evaluates(example, one_thread, tmp_path, capsys):
    example.main(["--frames", "128", "--worlds", "4", "--episode-steps", "16", "--out", str(tmp_path)])
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 128 and summary["iterations"] == 2
    assert len(summary["eval_returns"]) == 2 and all(math.isfinite(r) for r in summary["eval_r_fair"])
    assert summary["eval_returns"][0] != summary["eval_returns"][1]  # the evaluation worlds differ
    scalars = Path(summary["folder"]) / Path(summary["folder"]).name / "scalars"
    r_fair = (scalars / "collection_uav_info_r_fair.csv").read_text().splitlines()
    assert len(r_fair) == 2 and all(math.isfinite(float(line.split(",")[1])) for line in r_fair)
