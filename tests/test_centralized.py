"""The centralized gymnasium face: gymnasium's and SB3's checkers, and agreement with the ParallelEnv."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import uav_marl
from uav_marl import parallel_env
from uav_marl.wrappers import CentralizedEnv


def test_gymnasium_check_env_warnings_as_errors(combo):
    env = gymnasium.make(uav_marl.CENTRALIZED_ID, **combo)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gymnasium_check_env(env.unwrapped)


def test_sb3_check_env_warnings_as_errors(combo):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(CentralizedEnv(**combo), warn=True)


def test_make_passes_overrides_and_flattens_spaces():
    env = gymnasium.make(uav_marl.CENTRALIZED_ID, n_uavs=2, wind="gust", max_cycles=10)
    assert env.unwrapped.config.n_uavs == 2 and env.unwrapped.config.wind.gust
    assert env.observation_space.shape == (24,) and env.action_space.shape == (4,)


def test_agrees_with_the_parallel_env():
    central, parallel = CentralizedEnv(), parallel_env()
    obs, _ = central.reset(seed=4)
    pobs, _ = parallel.reset(seed=4)
    np.testing.assert_array_equal(obs, np.concatenate([pobs[a] for a in parallel.agents]))
    rng = np.random.default_rng(0)
    for _ in range(256):
        action = rng.uniform(-1, 1, 6).astype(np.float32)
        obs, reward, terminated, truncated, info = central.step(action)
        pobs, prew, _, ptrunc, pinfo = parallel.step({a: action[2 * d:2 * d + 2]
                                                      for d, a in enumerate(parallel.agents)})
        np.testing.assert_array_equal(obs, np.concatenate([pobs[a] for a in pobs]))
        assert reward == prew["uav_0"] and not terminated and truncated == ptrunc["uav_0"]
        assert info["r_fair"] == pinfo["uav_0"]["r_fair"]
    assert truncated


def test_bad_actions_name_the_problem():
    env = CentralizedEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected \(6,\)"):
        env.step(np.zeros(4))
    bad = np.zeros(6)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="uav_1"):
        env.step(bad)
    env.step(np.zeros(6))
