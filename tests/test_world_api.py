"""The World's public planning API (upcoming, the motion model's displacement and inverse, the
recorded move), the profiling hook, one team reward and R_fair, and the inputs every face refuses
or accepts the same way."""

from __future__ import annotations

import ast
import inspect
import math
import warnings

import numpy as np
import pytest

import uav_marl.controllers
from uav_marl import World, make_config, parallel_env
from uav_marl.core import ACTION_MAPPINGS, team_reward
from uav_marl.core.episode import step_metrics
from uav_marl.core.mobility import DragCoupling
from uav_marl.core.radio import fair_rate
from uav_marl.wrappers import BatchedVecEnv, CentralizedEnv


def test_upcoming_is_what_the_next_step_brings():
    config = make_config()
    world = World(config, batch_size=2)
    step = world.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        upcoming = world.upcoming()
        assert upcoming.t == step.t
        step = world.step(rng.uniform(-1, 1, (2, 3, 2)))
        np.testing.assert_array_equal(upcoming.hotspot_centre, step.hotspot_centre)
        np.testing.assert_array_equal(upcoming.ue_position, step.ue_position)
        np.testing.assert_array_equal(upcoming.wind, step.wind)
    np.testing.assert_array_equal(world.upcoming(0).wind, world.wind[0])


def test_upcoming_ues_are_the_rigid_groups_under_jitter_and_bad_steps_are_refused():
    world = World(make_config(hotspots__ue_jitter_std=2.0, max_cycles=4))
    with pytest.raises(RuntimeError, match="before reset"):
        world.upcoming()
    world.reset(seed=0)
    upcoming = world.upcoming()
    step = world.step(np.zeros((1, 3, 2)))
    np.testing.assert_array_equal(upcoming.ue_position, step.hotspot_centre[:, :, None, :] + world.offsets)
    assert 0.0 < np.abs(step.ue_position - upcoming.ue_position).max() < 20.0  # the jitter is not known ahead
    for t in (-1, 4, 1.5):
        with pytest.raises(ValueError, match="allowed: a step from 0 to 3"):
            world.upcoming(t)


@pytest.mark.parametrize("coupling", ["kinematic", "drag"])
def test_displacement_predicts_the_step_and_move_for_inverts_it(coupling):
    world = World(make_config(uavs__wind_coupling=coupling, uavs__r_max=60.0), batch_size=3)
    step = world.reset(seed=1, uav_positions=np.zeros((3, 2)))
    rng = np.random.default_rng(2)
    for _ in range(6):
        action = rng.uniform(-1, 1, (3, 3, 2))
        wind = world.upcoming().wind
        move = ACTION_MAPPINGS["polar"].move(action, 60.0)
        predicted = world.kinematics.displacement(move, wind)
        wanted = rng.uniform(-30, 30, (3, 3, 2))
        np.testing.assert_allclose(world.kinematics.displacement(world.kinematics.move_for(wanted, wind), wind),
                                   wanted, atol=1e-9)
        before = step.uav_position
        step = world.step(action)
        np.testing.assert_allclose(step.uav_position - before, predicted, atol=1e-9)


def test_the_step_records_its_commanded_move():
    config = make_config(uavs__action_mapping="cartesian")
    world = World(config)
    step = world.reset(seed=0)
    assert np.array_equal(step.move, np.zeros((1, 3, 2)))
    action = np.array([[[0.5, 0.0], [2.0, 2.0], [-0.1, 0.3]]])
    before = step.uav_position
    step = world.step(action)
    np.testing.assert_array_equal(step.move, ACTION_MAPPINGS["cartesian"].move(action, config.uavs.r_max))
    np.testing.assert_allclose(step.drift[0], np.linalg.norm(step.uav_position - before - step.move, axis=-1)[0])


def test_controllers_use_only_the_public_planning_api():
    tree = ast.parse(inspect.getsource(uav_marl.controllers))
    read = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            owner = node.value
            if (isinstance(owner, ast.Name) and owner.id == "world") or (
                    isinstance(owner, ast.Attribute) and owner.attr == "world"):
                read.add(node.attr)
    assert read <= {"upcoming", "kinematics"}, read
    source = inspect.getsource(uav_marl.controllers)
    for internal in ("batched_tracks", "offsets", ".wind[", "drag_coefficient", "expm1", "np.exp(-"):
        assert internal not in source, internal


def test_stage_calls_is_the_profiling_hook():
    world = World(make_config(), batch_size=2)
    with pytest.raises(RuntimeError, match="before reset"):
        world.stage_calls(np.zeros((2, 3, 2)))
    world.reset(seed=0)
    stages = world.stage_calls(np.zeros((2, 3, 2)))
    assert list(stages) == ["mobility", "channel", "fading", "metrics", "aoa", "observation"]
    assert stages["fading"]().shape == (2, 3, 10, 3, 25)
    sinr_db, rates, share = stages["metrics"]()
    assert sinr_db.shape == rates.shape == (2, 3, 10) and share.shape == (2, 3)
    assert stages["observation"]().shape == (2, 3, 12)
    stages["mobility"]()
    stages["channel"]()
    stages["aoa"]()


def test_r_fair_and_the_team_reward_are_one_definition_everywhere():
    world = World(make_config(reward__kind="local"), batch_size=3)
    step = world.reset(seed=0)
    for _ in range(3):
        step = world.step(np.random.default_rng(0).uniform(-1, 1, (3, 3, 2)))
    np.testing.assert_array_equal(step.r_fair, fair_rate(step.ue_rate_mbps, world.config.metrics.rate_floor_mbps))
    np.testing.assert_array_equal(step_metrics(step, world.config.metrics)["reward"], team_reward(step.reward))
    central = CentralizedEnv(reward__kind="local")
    central.reset(seed=5)
    _, reward, *_ = central.step(np.full(6, 0.2, dtype=np.float32))
    assert reward == team_reward(central.parallel.last_step.reward)[0]
    native = BatchedVecEnv(num_worlds=1, layout="centralized", reward__kind="local")
    native.seed(5)
    native.reset()
    _, rewards, _, _ = native.step(np.full((1, 6), 0.2, dtype=np.float32))
    assert rewards[0] == np.float32(reward)


def test_tiny_drag_coasts_instead_of_moving_kinematically():
    # tau = 2.5e300 s: over one second the UAV keeps its velocity; 1 - exp(-dt/tau) rounds to 0.
    config = make_config(wind="constant", wind__ramp_steps=0, uavs__wind_coupling="drag",
                         uavs__drag_coefficient=1e-300)
    world = World(config)
    step = world.reset(seed=0, uav_positions=np.zeros((3, 2)))
    velocity = world.kinematics.velocity.copy()
    assert np.linalg.norm(velocity, axis=-1) == pytest.approx(10.0)
    step = world.step(np.array([[[0.0, 1.0]] * 3]))  # a full 20 m east would be commanded
    np.testing.assert_allclose(step.uav_position, velocity * config.world.dt, atol=1e-9)
    np.testing.assert_allclose(world.kinematics.velocity, velocity, atol=1e-9)
    tau = config.uavs.mass / config.uavs.drag_coefficient
    assert isinstance(world.kinematics, DragCoupling) and world.kinematics.lag == tau * -math.expm1(-1.0 / tau)


# --- numpy integers in configs, and actions that are not real numbers ------------------------------

def test_numpy_integers_and_bools_count_in_configs():
    config = make_config(n_uavs=np.int64(2), max_cycles=np.int32(5), channel__fading=np.bool_(False))
    assert (config.n_uavs, config.episode.max_steps, config.channel.fading) == (2, 5, False)
    assert type(config.episode.max_steps) is int and type(config.channel.fading) is bool
    assert World(config, batch_size=np.int64(2)).batch_size == 2
    assert parallel_env(n_uavs=np.int64(2)).possible_agents == ["uav_0", "uav_1"]
    assert BatchedVecEnv(num_worlds=np.int64(2), n_uavs=np.uint8(2)).num_envs == 2


@pytest.mark.parametrize("bad", [["0.5", "0.1"], [0.5 + 1j, 0.1], np.array([0.2, 0.1], dtype=complex),
                                 np.array(["1", "0"])])
def test_numeric_strings_and_complex_actions_are_refused_everywhere(bad):
    world = World(make_config())
    world.reset(seed=0)
    before = world.position.copy()
    with pytest.raises(TypeError, match="expected real numbers"):
        world.step(np.array([[bad, [0.0, 0.0], [0.0, 0.0]]]))
    assert np.array_equal(world.position, before) and world.t == 0
    env = parallel_env()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"uav_1: action .* is not numeric"):
        env.step({"uav_0": np.zeros(2), "uav_1": bad, "uav_2": np.zeros(2)})
    assert env.world.t == 0
    central = CentralizedEnv()
    central.reset(seed=0)
    with pytest.raises(TypeError, match="uav_0"):
        central.step(np.concatenate([np.asarray(bad), np.zeros(4)]))
    native = BatchedVecEnv(num_worlds=1, layout="shared")
    native.reset()
    with pytest.raises(TypeError, match="expected real numbers"):
        native.step(np.array([bad, [0, 0], [0, 0]]))


def test_integer_and_object_actions_of_real_numbers_still_work():
    env = parallel_env()
    env.reset(seed=0)
    env.step({"uav_0": [0, 1], "uav_1": np.array([1, -1], dtype=np.int8), "uav_2": np.array([0.5, 0], dtype=object)})
    assert env.world.t == 1


# --- one policy for unknown reset options ----------------------------------------------------------

def test_every_face_ignores_unknown_reset_options_with_a_warning():
    faces = {"parallel": lambda o: parallel_env().reset(seed=0, options=o),
             "centralized": lambda o: CentralizedEnv().reset(seed=0, options=o)}

    def native(options):
        venv = BatchedVecEnv(num_worlds=1)
        venv.set_options(options)
        return venv.reset()

    faces["native"] = native
    for reset in faces.values():
        with pytest.warns(UserWarning, match=r"reset options: ignoring unknown \['colour'\]"):
            reset({"colour": "red", "uav_positions": np.zeros((3, 2))})
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            reset({"uav_positions": np.zeros((3, 2))})
    with pytest.raises(TypeError, match="reset options: got list"):
        parallel_env().reset(options=["uav_positions"])
