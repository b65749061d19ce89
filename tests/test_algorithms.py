"""Algorithms own what they know: a toy algorithm added through the registry alone trains,
resumes, evaluates and reports from the command line; ARCHITECTURE.md's SAC recipe works as
written; the algorithms' and the run's own checks are one-line errors (exit code 2)."""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import re
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import A2C

from conftest import crash_after_first_checkpoint
from uav_marl import ConfigError
from uav_marl.cli import main
from uav_marl.config.fields import Section, bounded
from uav_marl.train.acting_policy import acting_state, write_acting_policy
from uav_marl.train.algorithms import ALGORITHMS, Algorithm
from uav_marl.train.config import make_train_config, train_config_from_dict, train_config_to_dict, training_digest
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import load_run_model

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class ToyConfig(Section):
    """SB3's A2C with small networks, an algorithm this test adds."""

    section = "toy"
    learning_rate: float = bounded(7e-4, gt=0.0, le=1.0)
    """RMSprop learning rate."""
    n_steps: int = bounded(4, ge=1, le=1024)
    """Vector steps per update."""
    hidden_units: int = bounded(16, ge=1, le=256)
    """Units of each of the two hidden layers."""


class Toy(Algorithm):
    """A2C, known to uav-marl through this object alone (its section key differs from its name)."""

    section = ToyConfig
    model = A2C

    def build(self, config, venv):
        toy = self.settings(config)
        return A2C("MlpPolicy", venv, learning_rate=toy.learning_rate, n_steps=toy.n_steps,
                   policy_kwargs={"net_arch": [toy.hidden_units] * 2}, seed=config.run.seed, device="cpu", verbose=0)

    def cycle(self, config, n_envs):
        return self.settings(config).n_steps

    def run_settings(self, config):
        return f"2x{self.settings(config).hidden_units}, n_steps {self.settings(config).n_steps}"


@contextlib.contextmanager
def registered(name, algorithm):
    ALGORITHMS.register(name, algorithm)
    try:
        yield algorithm
    finally:
        ALGORITHMS.unregister(name)


def metrics(run_dir, kind):
    return pd.read_csv(RunDir(run_dir).metrics_csv(kind)).drop(columns=["wall_seconds"])


def weights(run_dir):
    return [p.detach().clone() for p in load_policy(run_dir).model.policy.parameters()]


@pytest.mark.slow
def test_a_toy_algorithm_added_through_the_registry_trains_resumes_evaluates_and_reports(tmp_path, monkeypatch,
                                                                                         capsys):
    train = ["train", "--preset", "smoke", "--run.algo", "toy_a2c", "--toy.n-steps", "8", "--run.episodes", "8",
             "--run.checkpoint-every-episodes", "4"]
    with registered("toy_a2c", Toy()):
        assert main([*train, "--run-dir", str(tmp_path / "reference")]) == 0
        run = RunDir(tmp_path / "reference")
        config = run.config()
        assert (config.run.algo, config.toy.n_steps) == ("toy_a2c", 8)
        assert "toy" in train_config_to_dict(config) and run.manifest()["algo"] == "toy_a2c"
        # what it trains on: run, env and its own section, not the others' (nor the name 'toy_a2c')
        assert training_digest(dataclasses.replace(config, td3=dataclasses.replace(config.td3, tau=0.5))) == \
            training_digest(config) != training_digest(dataclasses.replace(config, toy=ToyConfig(n_steps=2)))

        crash_after_first_checkpoint(monkeypatch, lambda: main([*train, "--run-dir", str(tmp_path / "crashed")]))
        assert main(["train", "--resume", str(tmp_path / "crashed")]) == 0
        for kind in ("train", "eval"):
            pd.testing.assert_frame_equal(metrics(tmp_path / "crashed", kind), metrics(tmp_path / "reference", kind))
        for resumed, uninterrupted in zip(weights(tmp_path / "crashed"), weights(tmp_path / "reference"), strict=True):
            torch.testing.assert_close(resumed, uninterrupted, rtol=0, atol=0)

        evaluation, report = tmp_path / "evaluation", tmp_path / "report"
        assert main(["evaluate", f"toy={run.path}", "static", "--out", str(evaluation), "--episodes", "1",
                     "--no-sweep", "--scenarios", "eval-a", "eval-b"]) == 0
        assert "| toy |" in (evaluation / "summary.md").read_text()
        assert main(["report", "--evaluation", str(evaluation), "--runs", str(run.path), "--out", str(report)]) == 0
        assert "): TOY centralized, 8 episodes of 16 steps" in (report / "report.md").read_text()
    capsys.readouterr()
    with pytest.raises(ConfigError, match=r"run.algo: got 'toy_a2c'"):  # unregistered: neither a name nor a section
        make_train_config("smoke", run__algo="toy_a2c")
    with pytest.raises(ConfigError, match="unknown key 'toy'"):
        train_config_from_dict({"toy": {"n_steps": 8}})


def test_a_section_key_is_one_algorithms_own():
    with pytest.raises(ValueError, match="has section 'td3', which td3 has already"):
        ALGORITHMS.register("td3_again", type("TD3Again", (Toy,), {"section": type(make_train_config().td3)})())
    with pytest.raises(TypeError, match="must be an Algorithm instance"):
        ALGORITHMS.register("a_class", Toy)
    assert "td3_again" not in ALGORITHMS and "a_class" not in ALGORITHMS


def recipe_blocks(heading):
    """The python blocks of ARCHITECTURE.md's recipe `heading`, less the indent of their fence."""
    text = (ROOT / "ARCHITECTURE.md").read_text()
    section = text.split(f"\n### {heading}", 1)[1].split("\n### ", 1)[0]
    return [re.sub(f"(?m)^{indent}", "", block)
            for indent, block in re.findall(r"(?ms)^( *)```python\n(.*?)^\1```", section)]


@pytest.fixture
def sac():
    """ARCHITECTURE.md's SAC recipe, as written: its module (as `uav_marl.train.algorithms.sac`),
    then its registration."""
    module_code, registration = recipe_blocks("A training algorithm, e.g. SAC")
    module = types.ModuleType("uav_marl.train.algorithms.sac")
    sys.modules[module.__name__] = module
    try:
        exec(module_code, module.__dict__)
        exec(registration, {"ALGORITHMS": ALGORITHMS})
        yield module
    finally:
        if "sac" in ALGORITHMS:
            ALGORITHMS.unregister("sac")
        del sys.modules[module.__name__]


@pytest.mark.slow
def test_the_sac_recipe_trains_resumes_and_checks_its_warmup(sac, tmp_path, capsys):
    smoke = ["train", "--preset", "smoke", "--algo", "sac", "--run.episodes", "8", "--run.checkpoint-every-episodes",
             "4"]
    assert main([*smoke, "--run-dir", str(tmp_path / "sac"), "--sac.tau", "0.01"]) == 0
    run = RunDir(tmp_path / "sac")
    assert run.config().sac.tau == 0.01 and run.manifest()["update_cadence"]["update_to_data"] == 1.0
    assert (run.checkpoint(run.manifest()["checkpoints"][-1]["name"]).replay_buffer_file).is_file()
    assert main(["train", "--resume", str(run.path), "--run.episodes", "12"]) == 0
    assert list(metrics(run.path, "train")["episode"]) == list(range(1, 13))
    # The parameters it names as acting (what an archive keeps) act as the whole model.
    model, config = load_run_model(run.path)
    assert {key.split(".")[0] for key in acting_state(model, config)} == {"actor"}  # no critic
    policy = config.algorithm.load_model(run.final_policy, config, write_acting_policy(model, config, ""))
    obs = np.random.default_rng(0).uniform(-1, 1, (32, *model.observation_space.shape)).astype(np.float32)
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert main([*smoke, "--sac.warmup-steps", "10000", "--run-dir", str(tmp_path / "never")]) == 2
    assert "sac.warmup_steps: got 10000; allowed: fewer than the run's 128 environment steps" in capsys.readouterr().err


CHECKS = [
    # PPO normalises advantages over each minibatch: SB3 asserts batch_size > 1 (a traceback)
    ("ppo-batch-1", "--algo ppo --ppo.batch-size 1", {"run__algo": "ppo", "ppo__batch_size": 1},
     "ppo.batch_size: got 1; allowed: an integer >= 2"),
    # a minibatch larger than the rollout: SB3 would train on the whole rollout, with a warning
    ("ppo-batch-beyond-the-rollout", "--algo ppo --ppo.batch-size 64", {"run__algo": "ppo", "ppo__batch_size": 64},
     "ppo.batch_size: got 64; allowed: at most one rollout, ppo.n_steps x 2 environments = 32 transitions"),
    # every world trains a whole episode each round: 4096 worlds trained 4096 episodes for 4
    ("more-worlds-than-episodes", "--run.num-worlds 4096 --run.episodes 4",
     {"run__num_worlds": 4096, "run__episodes": 4}, "run.num_worlds: got 4096; allowed: at most run.episodes = 4"),
]


@pytest.mark.parametrize("case", CHECKS, ids=[c[0] for c in CHECKS])
def test_the_runs_and_algorithms_checks_are_one_line_errors(case, tmp_path, capsys):
    _, flags, overrides, expected = case
    try:
        code = main(["train", "--preset", "smoke", *flags.split(), "--run-dir", str(tmp_path / "run")])
    except SystemExit as exit_info:  # tyro's parse errors exit, as tyro does
        code = exit_info.code
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("uav-marl: error: "), lines
    assert expected in lines[0], lines[0]
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match=re.escape(expected)):
        make_train_config("smoke", **overrides)


def _compares_an_algorithm_name(tree: ast.AST, names: set[str]) -> list[int]:
    """Lines of `tree` that compare something with a registered algorithm's name (==, !=, in, not in)."""
    def is_name(node: ast.AST) -> bool:
        if isinstance(node, ast.Constant):
            return node.value in names
        return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and any(is_name(item) for item in node.elts)

    return [node.lineno for node in ast.walk(tree) if isinstance(node, ast.Compare)
            and any(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in node.ops)
            and any(is_name(side) for side in [node.left, *node.comparators])]


def test_no_module_outside_the_registry_compares_an_algorithm_name():
    # The claims module is the one place that knows the paper's algorithm pair (PAPER_PAIR), by name.
    allowed = {ROOT / "train" / "algorithms", ROOT / "uav_marl" / "study" / "claims.py"}
    names = set(ALGORITHMS)
    found = {}
    for folder in ("uav_marl", "train", "wrappers"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if any(path == place or place in path.parents for place in allowed):
                continue
            lines = _compares_an_algorithm_name(ast.parse(path.read_text(), str(path)), names)
            if lines:
                found[str(path.relative_to(ROOT))] = lines
    assert not found, f"algorithm names compared outside train/algorithms: {found}"
    planted = ast.parse('if config.run.algo == "td3":\n    pass\nok = algo in ("ppo", "x")\n')
    assert _compares_an_algorithm_name(planted, names) == [1, 3]
