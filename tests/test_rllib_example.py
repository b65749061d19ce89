"""RLlib as a second client: the shipped example trains shared PPO on the PettingZoo env unchanged."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo_shared.py"


@pytest.mark.slow
def test_rllib_ppo_with_parameter_sharing_trains_two_iterations():
    pytest.importorskip("ray.rllib.algorithms.ppo", reason="needs the rllib extra: pip install 'uav-marl[rllib]'")
    spec = importlib.util.spec_from_file_location("rllib_ppo_shared", EXAMPLE)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    summaries = example.train(iterations=2, batch=384, episode_steps=32)
    assert [s["iteration"] for s in summaries] == [1, 2]
    assert 0 < summaries[0]["env_steps"] < summaries[1]["env_steps"]
    assert all(math.isfinite(s["episode_return_mean"]) for s in summaries)
