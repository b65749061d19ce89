"""BenchMARL's algorithms as registered training paths: ordinary run directories (the same CSV columns
as an SB3 run's, checkpoints, a final model our evaluation rolls out), exact resume, the gradient
updates they report, study arms naming their framework, and their model files loaded without
unpickling. Runs are the smoke preset's (4 episodes of 16 steps, seconds each)."""

from __future__ import annotations

import dataclasses
import io
import json
import pickle
import re
import subprocess
import sys
import zipfile

import pandas as pd
import pytest
import yaml

pytest.importorskip("benchmarl", reason="needs the marl extra (see the Makefile's install lines)")

import torch

from conftest import Crash, crash_after_first_checkpoint
from uav_marl.benchmarl import BENCHMARL_ALGORITHMS
from uav_marl.cli import main
from uav_marl.config import ConfigError
from uav_marl.study.final_eval import final_evaluation
from uav_marl.study.spec import load_spec
from uav_marl.train.algorithms import ALGORITHMS
from uav_marl.train.algorithms.benchmarl import EXPERIMENT_FIELDS, BenchMARLAlgorithm
from uav_marl.train.benchmarl_learner import read_model_zip
from uav_marl.train.config import make_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import CheckpointError, RunDir
from uav_marl.train.runner import resume, train

pytestmark = pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated:DeprecationWarning")

BENCHMARL = [name for name, algorithm in ALGORITHMS.items() if isinstance(algorithm, BenchMARLAlgorithm)]


def write_spec(path, spec: dict):
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def run_cli(*args: str) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "uav_marl.cli", *args], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def smoke(algo: str, **overrides):
    return make_train_config("smoke", run__algo=algo, run__mode="shared", **overrides)


def metrics(run_dir, kind: str) -> pd.DataFrame:
    return pd.read_csv(RunDir(run_dir).metrics_csv(kind)).drop(columns="wall_seconds")


@pytest.fixture(scope="module")
def ppo_shared_run(tmp_path_factory):
    return train(smoke("ppo"), tmp_path_factory.mktemp("ppo") / "run")


def test_registered_with_benchmarls_names_and_every_algorithm_field():
    assert BENCHMARL == ["mappo", "ippo", "maddpg", "masac"]
    for name in BENCHMARL:
        algorithm = ALGORITHMS[name]
        assert algorithm.framework == "benchmarl" and algorithm.benchmarl_name in BENCHMARL_ALGORITHMS
        theirs = {f.name for f in dataclasses.fields(BENCHMARL_ALGORITHMS[name])}
        ours = {f.name for f in dataclasses.fields(algorithm.section)} - set(EXPERIMENT_FIELDS)
        assert ours == theirs, name  # every field of BenchMARL's algorithm config, nothing else


@pytest.mark.parametrize("algo", BENCHMARL)
def test_a_run_is_an_ordinary_run_directory(algo, tmp_path, ppo_shared_run):
    assert main(["train", "--preset", "smoke", "--run.algo", algo, "--run.mode", "shared",
                 "--run-dir", str(tmp_path / "run")]) == 0
    run = RunDir(tmp_path / "run")
    manifest = run.manifest()
    assert manifest["finished"] and manifest["algo"] == algo and manifest["code_revision"] is not None
    assert manifest["benchmarl"]["versions"]["benchmarl"] == "1.5.2"
    assert len(manifest["checkpoints"]) == 2 and run.final_model.is_file()
    for kind in ("train", "eval"):  # the same columns as an SB3 run's
        assert list(metrics(run.path, kind).columns) == list(metrics(ppo_shared_run, kind).columns)
    train_rows = metrics(run.path, "train")
    assert list(train_rows["episode"]) == [1, 2, 3, 4] and train_rows["r_fair"].notna().all()
    # transitions counted as a shared SB3 run counts them: 2 worlds x 16 steps x 3 UAVs per round
    assert list(train_rows["env_steps"]) == list(metrics(ppo_shared_run, "train")["env_steps"]) == [96, 96, 192, 192]
    config = run.config()
    info = final_evaluation(run.path, episodes=2, sweep_speeds=(0.0,), sweep_episodes=1)
    rounds = config.rounds
    batches = rounds * config.env.episode.max_steps // config.algorithm.cycle(config, config.run.num_worlds)
    assert info["gradient_steps"] == batches * config.algorithm.optimizer_steps(config) > 0
    assert info["env_steps"] == config.total_steps and info["algo"] == algo
    policy = load_policy(run.path)
    assert policy.source["finished"] and policy.source["episodes"] == 4


@pytest.mark.parametrize("algo", ["mappo", "maddpg"])
def test_resume_after_a_crash_trains_exactly_as_the_uninterrupted_run(algo, tmp_path, monkeypatch):
    config = smoke(algo, run__episodes=6)
    train(config, tmp_path / "reference")
    crash_after_first_checkpoint(monkeypatch, lambda: train(config, tmp_path / "crashed"))
    if algo == "mappo":  # in a fresh process, as after a kill
        run_cli("train", "--resume", str(tmp_path / "crashed"))
    else:
        resume(tmp_path / "crashed")
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics(tmp_path / "crashed", kind), metrics(tmp_path / "reference", kind))
    final = [read_model_zip(RunDir(tmp_path / run).final_model)[1]["policy"] for run in ("reference", "crashed")]
    assert final[0].keys() == final[1].keys()
    assert all(torch.equal(final[0][key], final[1][key]) for key in final[0] if isinstance(final[0][key], torch.Tensor))


def test_benchmarls_own_state_alone_would_not_resume_exactly(tmp_path, monkeypatch):
    """The control of the test above: without the Adam states this learner adds to BenchMARL's
    checkpoint, the resumed run trains differently."""
    config = smoke("mappo", run__episodes=6)
    train(config, tmp_path / "reference")
    crash_after_first_checkpoint(monkeypatch, lambda: train(config, tmp_path / "crashed"))
    monkeypatch.setattr(torch.optim.Adam, "load_state_dict", lambda self, state: None)
    resume(tmp_path / "crashed")
    later = metrics(tmp_path / "reference", "eval")["episode"] > 2
    assert not metrics(tmp_path / "crashed", "eval")[later].equals(metrics(tmp_path / "reference", "eval")[later])


def test_settings_that_cannot_train_are_one_line_errors():
    with pytest.raises(ConfigError, match=re.escape("run.mode: got 'centralized'; allowed: 'shared' for MAPPO")):
        make_train_config("smoke", run__algo="mappo")
    with pytest.raises(ConfigError, match=re.escape("run.vec_env: got 'supersuit'; allowed: 'native' for MASAC")):
        smoke("masac", run__vec_env="supersuit")
    with pytest.raises(ConfigError, match=re.escape("mappo.minibatch_size: got 64; allowed: at most one rollout")):
        smoke("mappo", mappo__minibatch_size=64)
    with pytest.raises(ConfigError, match=re.escape("masac.target_entropy: got 'high'")):
        smoke("masac", masac__target_entropy="high")


def test_a_study_arm_names_its_framework_and_algorithm_with_nested_overrides():
    spec = load_spec({"name": "ctde", "train_preset": "smoke", "arms": {
        "mappo": {"run": {"framework": "benchmarl", "algo": "mappo", "mode": "shared"}, "mappo": {"clip_epsilon": 0.1}},
        "ppo": {"run": {"framework": "sb3", "algo": "ppo", "mode": "shared"}}}})
    mappo, ppo = (trial.config for trial in spec.trials())
    assert mappo.algorithm.title == "MAPPO" and mappo.mappo.clip_epsilon == 0.1 and ppo.run.algo == "ppo"
    with pytest.raises(ConfigError, match=re.escape("arm 'm': run.framework: got 'benchmarl', but run.algo 'td3'")):
        load_spec({"name": "x", "train_preset": "smoke", "arms": {"m": {"run": {"framework": "benchmarl"}}}})
    with pytest.raises(ConfigError, match=re.escape("run.framework: got 'benchmark'; allowed: 'benchmarl', 'sb3'")):
        load_spec({"name": "x", "train_preset": "smoke", "arms": {"m": {"run": {"framework": "benchmark"}}}})


def test_a_model_file_with_a_pickled_object_is_refused_unloaded(tmp_path):
    forged = tmp_path / "model.zip"
    with zipfile.ZipFile(forged, "w") as archive:
        archive.writestr("info.json", json.dumps({"format": "uav-marl-benchmarl/1", "algorithm": "mappo",
                                                  "env_steps": 0, "gradient_updates": 0, "frames": 0,
                                                  "exploration_anneal_frames": None}))
        buffer = io.BytesIO()
        torch.save({"weights": Crash()}, buffer)  # an object torch.load(weights_only=True) refuses
        archive.writestr("policy.pt", buffer.getvalue())
    with pytest.raises(CheckpointError, match=re.escape("this project wrote (its weights are not plain")):
        read_model_zip(forged)
    forged.write_bytes(pickle.dumps({"policy": 1}))
    with pytest.raises(CheckpointError, match=re.escape("not a BenchMARL model this project wrote")):
        read_model_zip(forged)


@pytest.mark.slow
def test_a_study_with_a_ctde_arm_runs_reports_and_is_reused(tmp_path):
    """A MAPPO arm beside a shared PPO arm through `uav-marl study`: the report's budgets state each
    arm's gradient updates and time-to-target covers it; a second study reuses its trials."""
    spec = {"name": "ctde", "train_preset": "smoke", "seeds": [0],
            "arms": {"mappo": {"run": {"framework": "benchmarl", "algo": "mappo", "mode": "shared"}},
                     "ppo_shared": {"run": {"algo": "ppo", "mode": "shared"}}},
            "compare": [["mappo", "ppo_shared"]]}
    spec_file = write_spec(tmp_path / "ctde.yaml", spec)
    study = tmp_path / "study"
    run_cli("study", "run", str(spec_file), "--out", str(study), "--max-concurrent", "2")
    run_cli("study", "report", str(study), "--episodes", "2")
    budgets = pd.read_csv(study / "report" / "budgets.csv").set_index("arm")
    mappo = RunDir(study / "trials" / "mappo" / "seed_0")
    config = mappo.config()
    assert budgets.loc["mappo", "gradient_steps"] == 2 * config.algorithm.optimizer_steps(config)  # 2 rollouts
    assert budgets.loc["mappo", "episodes"] == budgets.loc["ppo_shared", "episodes"] == 4
    assert set(pd.read_csv(study / "report" / "time_to_target.csv")["arm"]) >= {"mappo", "ppo_shared"}
    assert "mappo" in (study / "report" / "report.md").read_text()
    grown = write_spec(tmp_path / "grown.yaml", {**spec, "name": "grown", "arms": {
        **spec["arms"], "ippo": {"run": {"framework": "benchmarl", "algo": "ippo", "mode": "shared"}}},
        "compare": [["mappo", "ippo"]]})
    second = tmp_path / "second"
    run_cli("study", "run", str(grown), "--out", str(second), "--reuse", str(study))
    reused = json.loads((second / "engine.json").read_text())["reused"]
    assert set(reused) == {"mappo/seed_0", "ppo_shared/seed_0"}
    assert RunDir(second / "trials" / "ippo" / "seed_0").finished()


def test_the_marl_study_is_benchmarls_four_beside_the_comparison_arms_it_reuses():
    from uav_marl.train.config import training_digest

    marl, comparison = load_spec("marl"), load_spec("comparison")
    assert set(marl.arms) == {*comparison.arms, "mappo", "ippo", "maddpg", "masac"} and len(marl.seeds) == 5
    by_key = {t.key: t.config for t in marl.trials()}
    for trial in comparison.trials():  # the same training as comparison's: --reuse copies them
        assert training_digest(by_key[trial.key]) == training_digest(trial.config)
    for algo in ("mappo", "ippo", "maddpg", "masac"):
        config = by_key[f"{algo}/seed_0"]
        assert config.run.algo == algo and config.run.mode == "shared" and config.run.episodes == 960
        assert config.env == by_key["ppo_shared/seed_0"].env  # the paper's wind, the quick preset's env
    assert ("mappo", "ippo") in marl.compare and ("mappo", "ppo_shared") in marl.compare


def test_a_rollout_that_does_not_divide_the_episode_trains_whole_chunks(tmp_path):
    """n_steps 5 of 16-step episodes: one chunk is lcm(16, 5) = 80 steps, 10 episodes of 2 worlds,
    past the budget of 4, as an SB3 run's last chunk goes past it; BenchMARL's collector lasts it."""
    config = smoke("mappo", mappo__n_steps=5, mappo__minibatch_size=4)
    train(config, tmp_path / "run")
    assert len(metrics(tmp_path / "run", "train")) == 10 and RunDir(tmp_path / "run").finished()


def test_off_policy_settings_that_cannot_train_as_meant_are_caught_before_the_run():
    with pytest.raises(ConfigError, match=re.escape("maddpg.warmup_steps: got 64; allowed: fewer than the run's 64")):
        smoke("maddpg", maddpg__warmup_steps=64)
    with pytest.raises(ConfigError, match=re.escape("maddpg.exploration_end: got 0.9; allowed: at most")):
        smoke("maddpg", maddpg__exploration_end=0.9)
    with pytest.raises(ConfigError, match=re.escape("masac.min_alpha: got 2; allowed: at most masac.max_alpha = 1")):
        smoke("masac", masac__min_alpha=2.0, masac__max_alpha=1.0)
    with pytest.raises(ConfigError, match=re.escape("masac.max_alpha: got 0")):
        smoke("masac", masac__max_alpha=0.0)
    with pytest.warns(UserWarning, match=re.escape("masac.update_to_data = 0.01 realised as 0.03125")):
        smoke("masac", masac__update_to_data=0.01)


def test_an_extended_run_keeps_the_exploration_schedule_it_started_with(tmp_path):
    """As an extended TD3 run does: MADDPG's noise anneals over a third of the budget it started with
    (4 episodes: 64 frames, 21 of them), not of the new one."""
    train(smoke("maddpg"), tmp_path / "run")
    resume(tmp_path / "run", run__episodes=8)
    info, _ = read_model_zip(RunDir(tmp_path / "run").final_model)
    assert info["exploration_anneal_frames"] == 21 and info["frames"] == 128
