"""The SB3 vector faces: the native batched env (both layouts) and the SuperSuit path."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import TD3
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor

from uav_marl import parallel_env
from uav_marl.wrappers import BatchedVecEnv, CentralizedEnv, supersuit_vec_env

MAKERS = {
    "native-centralized": lambda **kw: BatchedVecEnv(num_worlds=3, layout="centralized", **kw),
    "native-shared": lambda **kw: BatchedVecEnv(num_worlds=3, layout="shared", **kw),
    "supersuit": lambda **kw: supersuit_vec_env(num_worlds=2, **kw),
}


def check_vec_env(venv: VecEnv, episode_length: int) -> None:
    """The VecEnv contract SB3 relies on, under SB3's own NaN checker and monitor."""
    n = venv.num_envs
    checked = VecMonitor(VecCheckNan(venv, raise_exception=True))
    assert len(venv.seed(5)) == n
    first = checked.reset()
    assert first.shape == (n, *venv.observation_space.shape) and first.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in first)
    rng = np.random.default_rng(0)
    for t in range(episode_length):
        actions = rng.uniform(-1, 1, (n, *venv.action_space.shape)).astype(np.float32)
        obs, rewards, dones, infos = checked.step(actions)
        assert obs.shape == first.shape and rewards.shape == (n,) and dones.shape == (n,)
        assert isinstance(infos, list) and len(infos) == n and all(isinstance(i, dict) for i in infos)
        last = t == episode_length - 1
        assert dones.all() == last and dones.any() == last
    for info in infos:  # auto-reset: terminal observation, truncation flag and episode records
        assert venv.observation_space.contains(info["terminal_observation"])
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == episode_length
    assert all(venv.observation_space.contains(o) for o in obs)
    assert venv.get_attr("render_mode") == [None] * n
    assert len(venv.get_attr("config", indices=[0, 1])) == 2
    venv.set_attr("probe", 1)
    assert venv.get_attr("probe", indices=0) == [1]
    assert venv.env_is_wrapped(VecMonitor) == [False] * n
    venv.seed(5)
    assert np.array_equal(venv.reset(), first)  # seeding makes resets reproducible


@pytest.mark.parametrize("name", list(MAKERS))
def test_sb3_vec_env_contract(name):
    check_vec_env(MAKERS[name](max_cycles=12), episode_length=12)


@pytest.mark.parametrize("name", list(MAKERS))
@pytest.mark.parametrize("overrides", [{"n_uavs": 1, "channel__model": "uma_av"},
                                       {"n_uavs": 4, "observation__position_source": "dead_reckoning"}])
def test_vec_envs_over_configs(name, overrides):
    check_vec_env(MAKERS[name](max_cycles=6, **overrides), episode_length=6)


def test_native_centralized_matches_the_centralized_env_at_b1():
    native, single = BatchedVecEnv(num_worlds=1, layout="centralized"), CentralizedEnv()
    native.seed(21)
    obs = native.reset()
    sobs, _ = single.reset(seed=21)
    np.testing.assert_array_equal(obs[0], sobs)
    rng = np.random.default_rng(1)
    for _ in range(256):
        action = rng.uniform(-1, 1, 6).astype(np.float32)
        obs, rewards, dones, infos = native.step(action[None])
        sobs, sreward, _, truncated, _ = single.step(action)
        if dones[0]:
            obs = infos[0]["terminal_observation"][None]
        np.testing.assert_array_equal(obs[0], sobs)
        assert rewards[0] == np.float32(sreward) and dones[0] == truncated


def test_native_shared_matches_the_parallel_env_at_b1():
    native, par = BatchedVecEnv(num_worlds=1, layout="shared"), parallel_env()
    native.seed(8)
    obs = native.reset()
    pobs, _ = par.reset(seed=8)
    np.testing.assert_array_equal(obs, np.stack([pobs[a] for a in par.possible_agents]))
    for _ in range(10):
        actions = np.random.default_rng(2).uniform(-1, 1, (3, 2)).astype(np.float32)
        obs, rewards, _, _ = native.step(actions)
        pobs, prew, *_ = par.step(dict(zip(par.possible_agents, actions, strict=True)))
        np.testing.assert_array_equal(obs, np.stack([pobs[a] for a in par.possible_agents]))
        np.testing.assert_array_equal(rewards, np.float32([prew[a] for a in par.possible_agents]))


def test_supersuit_matches_the_parallel_env():
    venv, par = supersuit_vec_env(num_worlds=1), parallel_env()
    venv.seed(3)
    obs = venv.reset()
    pobs, _ = par.reset(seed=3)
    np.testing.assert_array_equal(obs, np.stack([pobs[a] for a in par.possible_agents]))


def test_agent_id_one_hot_in_the_shared_observation():
    for venv in (BatchedVecEnv(num_worlds=2, layout="shared", observation__agent_id=True),
                 supersuit_vec_env(num_worlds=2, observation__agent_id=True)):
        obs = venv.reset()
        np.testing.assert_array_equal(obs[:, -3:], np.tile(np.eye(3, dtype=np.float32), (2, 1)))


def test_native_episode_metrics_and_physics():
    venv = BatchedVecEnv(num_worlds=2, layout="shared", max_cycles=3)
    venv.reset()
    for _ in range(3):
        _, _, _, infos = venv.step(np.zeros((6, 2), dtype=np.float32))
    assert infos[0]["episode_metrics"] == infos[2]["episode_metrics"]  # same world, agents 0 and 2
    assert set(infos[0]["episode_metrics"]) == {"reward", "r_fair", "sum_throughput_mbps"}
    assert venv.physics(5)["ue_rate_mbps"].shape == (3, 10)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((5, 2)))


def td3_on_supersuit(seed):
    venv = supersuit_vec_env(num_worlds=1)
    model = TD3("MlpPolicy", venv, seed=seed, learning_starts=100, batch_size=32,
                policy_kwargs={"net_arch": [32, 32]}, verbose=0)
    model.learn(total_timesteps=3 * 260)
    return model


def test_td3_learns_on_supersuit_reproducibly_and_bootstraps_at_the_time_limit():
    first, second = td3_on_supersuit(0), td3_on_supersuit(0)
    for p, q in zip(first.actor.parameters(), second.actor.parameters(), strict=True):
        assert np.array_equal(p.detach().numpy(), q.detach().numpy())
    buffer = first.replay_buffer
    assert np.array_equal(buffer.actions[:buffer.pos], second.replay_buffer.actions[:buffer.pos])
    # the transition into step 256 of every agent is a time-out, not a terminal state
    assert buffer.dones[255].all() and buffer.timeouts[255].all()
    assert buffer.timeouts[:255].sum() == 0 and buffer.timeouts[256:buffer.pos].sum() == 0


def test_final_step_physics_survive_the_auto_reset():
    supersuit = supersuit_vec_env(num_worlds=2, max_cycles=4)
    supersuit.reset()
    for _ in range(4):
        _, _, dones, infos = supersuit.step(np.zeros((6, 2), dtype=np.float32))
    assert dones.all()
    assert all(info["t"] == 4 and "episode_metrics" in info and "terminal_observation" in info for info in infos)
    assert all(info["t"] == 0 for info in supersuit.reset_infos)
    native = BatchedVecEnv(num_worlds=2, layout="shared", max_cycles=4)
    native.reset()
    for _ in range(4):
        _, _, _, infos = native.step(np.zeros((6, 2), dtype=np.float32))
    assert all(info["physics"]["t"] == 4 for info in infos)
    assert native.physics(0)["t"] == 0  # the world has already started its next episode


def test_per_step_physics_in_native_infos_is_opt_in():
    quiet = BatchedVecEnv(num_worlds=2, layout="centralized")
    quiet.reset()
    assert quiet.step(np.zeros((2, 6), dtype=np.float32))[3] == [{}, {}]
    verbose = BatchedVecEnv(num_worlds=2, layout="centralized", info_physics=True)
    verbose.reset()
    infos = verbose.step(np.zeros((2, 6), dtype=np.float32))[3]
    assert [i["physics"]["t"] for i in infos] == [1, 1]
    assert infos[0]["physics"]["ue_rate_mbps"].shape == (3, 10)


def test_env_method_runs_once_per_simulator():
    native = BatchedVecEnv(num_worlds=3, layout="shared")
    calls = []
    native.probe = lambda: calls.append(1) or len(calls)
    assert native.env_method("probe", indices=[0, 4, 8]) == [1, 1, 1] and len(calls) == 1
    supersuit = supersuit_vec_env(num_worlds=2)
    supersuit.reset()
    results = supersuit.env_method("get_sim_state", indices=[0, 1, 3])
    assert results[0] is results[1] and results[0] is not results[2]
