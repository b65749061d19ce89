"""The PettingZoo face: PettingZoo's own tests over config combinations, pickling, determinism,
fixed-structure infos, bad input, rendering and registration."""

from __future__ import annotations

import pickle
import types
import warnings

import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, state_test

import uav_marl
from uav_marl import env as aec_env
from uav_marl import parallel_env
from uav_marl.env import PETTINGZOO_PROBE, episode_metrics_from, reset_options

# PettingZoo's tests pass a probe option; it must not warn (a user's unknown option must).
pytestmark = pytest.mark.filterwarnings("error:reset options")


def test_pettingzoo_parallel_api(combo):
    parallel_api_test(parallel_env(**combo), num_cycles=300)


def test_pettingzoo_seed_test(combo):
    parallel_seed_test(lambda: parallel_env(**combo))


def test_pettingzoo_aec_api(combo):
    api_test(aec_env(**combo), num_cycles=30)


def test_pettingzoo_state_test(combo):
    state_test(aec_env(**combo), parallel_env(**combo), num_cycles=300)


def test_pettingzoo_max_cycles(combo):
    module = types.SimpleNamespace(parallel_env=lambda **kw: parallel_env(**combo, **kw),
                                   env=lambda **kw: aec_env(**combo, **kw))
    max_cycles_test(module)


@pytest.mark.parametrize("name", ["paper", "gust-uma_av"])
def test_pettingzoo_render(name):
    from conftest import COMBOS

    render_test(lambda render_mode=None: aec_env(render_mode=render_mode, **COMBOS[name]))


def random_episode(env, seed, action_seed=9):
    rng = np.random.default_rng(action_seed)
    trace = [env.reset(seed=seed)]
    while env.agents:
        trace.append(env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}))
    return trace


def test_full_episode_determinism(combo):
    # PettingZoo's seed test compares one step only (SPEC section 8): compare a whole episode.
    a, b = random_episode(parallel_env(**combo), 11), random_episode(parallel_env(**combo), 11)
    assert len(a) == 257
    for x, y in zip(a, b, strict=True):
        assert data_equivalence(x, y)
    c = random_episode(parallel_env(**combo), 12)
    assert not data_equivalence(a[-1][0], c[-1][0])


def test_pickle_round_trip(combo):
    env = parallel_env(**combo)
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config and clone.possible_agents == env.possible_agents
    assert data_equivalence(clone.reset(seed=5), env.reset(seed=5))
    assert data_equivalence(random_episode(clone, 6)[-1], random_episode(env, 6)[-1])


def test_spaces_rewards_and_info():
    env = parallel_env()
    obs, infos = env.reset(seed=0)
    assert env.observation_space("uav_0") is env.observation_space("uav_0")
    assert env.observation_space("uav_0").shape == (12,) and env.action_space("uav_1").shape == (2,)
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    info = infos["uav_0"]
    for key, shape in {"uav_position": (3, 2), "ue_position": (3, 10, 2), "hotspot_centre": (3, 2), "wind": (2,),
                       "ue_sinr_db": (3, 10), "ue_rate_mbps": (3, 10), "drift": (3,)}.items():
        assert np.shape(info[key]) == shape, key
    assert infos["uav_0"] is not infos["uav_1"]
    _, rewards, terminations, truncations, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert len(set(rewards.values())) == 1 and not any(terminations.values()) and not any(truncations.values())
    assert rewards["uav_0"] == pytest.approx(1 / (1 + np.exp(-0.25 * (infos["uav_0"]["r_fair"] - 20))))
    local = parallel_env(reward__kind="local")
    local.reset(seed=0)
    _, rewards, *_ = local.step({a: np.zeros(2) for a in local.agents})
    assert len(set(rewards.values())) == 3


def test_truncation_at_the_episode_length_with_episode_means():
    env = parallel_env(max_cycles=5)
    env.reset(seed=0)
    rewards, r_fair = [], []
    for t in range(5):
        _, reward, terminations, truncations, infos = env.step({a: np.zeros(2) for a in env.agents})
        assert not any(terminations.values())
        assert all(truncations.values()) == (t == 4)
        rewards.append(np.mean(list(reward.values())))
        r_fair.append(infos["uav_0"]["r_fair"])
    assert env.agents == []
    assert infos["uav_0"]["episode_reward"] == pytest.approx(np.mean(rewards), rel=1e-12)
    assert infos["uav_0"]["episode_r_fair"] == pytest.approx(np.mean(r_fair), rel=1e-12)
    assert episode_metrics_from(infos["uav_1"]) == {
        name: float(means[0]) for name, means in env.episode_metrics.means().items()}


def info_structure(infos):
    """Each agent's info as key -> (shape, dtype), requiring numeric values."""
    structure = {}
    for agent, info in infos.items():
        structure[agent] = {}
        for key, value in info.items():
            array = np.asarray(value)
            assert array.dtype.kind in "biuf", f"{agent} {key}: {array.dtype} is not numeric"
            structure[agent][key] = (array.shape, array.dtype)
    return structure


def test_infos_keep_one_numeric_structure_over_an_episode_and_the_next_reset(combo):
    # TorchRL's PettingZooWrapper builds its info spec from the reset infos (issue 24).
    env = parallel_env(**combo, max_cycles=24)
    _, infos = env.reset(seed=2)
    expected = info_structure(infos)
    assert set(expected) == set(env.possible_agents)
    assert all(infos[a]["episode_reward"] == 0.0 for a in env.possible_agents)
    rng = np.random.default_rng(0)
    while env.agents:
        *_, truncations, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        assert info_structure(infos) == expected
    assert all(truncations.values())
    assert info_structure(env.reset(seed=3)[1]) == expected
    assert info_structure(env.reset()[1]) == expected


def test_the_pettingzoo_probe_is_silent_and_a_users_unknown_options_warn():
    assert reset_options(PETTINGZOO_PROBE) == {}
    for options in ({"seed": 1}, {"options": {"uav_positions": np.zeros((3, 2))}}, {**PETTINGZOO_PROBE, "x": 1}):
        with pytest.warns(UserWarning, match="ignoring unknown"):
            assert reset_options(options) == {}
    with pytest.warns(UserWarning, match=r"ignoring unknown \['speed'\]"):
        parallel_env().reset(seed=0, options={"speed": 3})


def good_actions(env):
    return {a: np.array([0.1, 0.2], dtype=np.float32) for a in env.agents}


@pytest.mark.parametrize(("actions", "error", "message"), [
    (lambda env: {**good_actions(env), "uav_1": np.array([np.nan, 0.0])}, ValueError, "uav_1: .* NaN or inf"),
    (lambda env: {**good_actions(env), "uav_2": np.array([np.inf, 0.0])}, ValueError, "uav_2: .* NaN or inf"),
    (lambda env: {**good_actions(env), "uav_0": np.zeros(3)}, ValueError, r"uav_0: action has shape \(3,\)"),
    (lambda env: {a: v for a, v in good_actions(env).items() if a != "uav_1"}, KeyError, r"missing .*uav_1"),
    (lambda env: {**good_actions(env), "uav_9": np.zeros(2)}, KeyError, "unknown agents.*uav_9"),
    (lambda env: [np.zeros(2)] * 3, TypeError, "expected a dict"),
    (lambda env: {**good_actions(env), "uav_0": "left"}, TypeError, "uav_0: action 'left' is not numeric"),
])
def test_bad_actions_are_refused_without_corrupting_the_episode(actions, error, message):
    env, reference = parallel_env(), parallel_env()
    env.reset(seed=1)
    reference.reset(seed=1)
    with pytest.raises(error, match=message):
        env.step(actions(env))
    assert data_equivalence(env.step(good_actions(env)), reference.step(good_actions(reference)))


def test_step_after_the_episode_ended():
    env = parallel_env(max_cycles=1)
    env.reset(seed=0)
    env.step(good_actions(env))
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step({"uav_0": np.zeros(2)})
    with pytest.raises(RuntimeError, match="call reset"):
        parallel_env().step({})


@pytest.mark.parametrize(("seed", "error"), [("1", TypeError), (1.5, TypeError), (True, TypeError),
                                             (-1, ValueError), ([1], TypeError)])
def test_bad_seed_types(seed, error):
    env = parallel_env()
    env.reset(seed=0)
    with pytest.raises(error, match="seed"):
        env.reset(seed=seed)
    assert env.agents == env.possible_agents  # the running episode is still there
    env.step(good_actions(env))
    assert parallel_env().reset(seed=np.int64(4))[0]["uav_0"].shape == (12,)


def test_reset_from_given_positions():
    env = parallel_env()
    _, infos = env.reset(seed=0, options={"uav_positions": np.zeros((3, 2))})
    np.testing.assert_array_equal(infos["uav_0"]["uav_position"], 0.0)
    with pytest.raises(ValueError, match="inside the area"):
        env.reset(options={"uav_positions": np.full((3, 2), 1e5)})


def test_render_modes():
    env = parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    env.close()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        silent = parallel_env()
        silent.reset(seed=0)
        assert silent.render() is None
    assert any("without specifying any render mode" in str(w.message) for w in caught)
    human = parallel_env(render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ansi")


def test_registered_in_pettingzoo():
    if not hasattr(pettingzoo, "make"):
        pytest.skip("this PettingZoo has no registry")
    env = pettingzoo.make("parallel", uav_marl.PARALLEL_ID, max_cycles=7, wind="gust")
    assert isinstance(env, uav_marl.UAVParallelEnv) and env.config.episode.max_steps == 7
    assert pettingzoo.make("aec", uav_marl.PARALLEL_ID).possible_agents == ["uav_0", "uav_1", "uav_2"]
