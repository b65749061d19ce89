"""The World: determinism, batch semantics, random-stream independence, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uav_marl import World, make_config
from uav_marl.core.geometry import action_to_move


def rollout(world, seed, steps=256, action_seed=123):
    rng = np.random.default_rng(action_seed)
    trace = [world.reset(seed=seed)]
    for _ in range(steps):
        trace.append(world.step(rng.uniform(-1, 1, (world.batch_size, world.n_uavs, 2))))
    return trace


def assert_same(a, b):
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        assert np.array_equal(x, y), field.name


def test_same_seed_same_256_steps_bit_for_bit(combo):
    cfg = make_config(**combo)
    first, second = rollout(World(cfg), 7), rollout(World(cfg), 7)
    assert first[-1].truncated and first[-1].t == 256
    for a, b in zip(first, second, strict=False):
        assert_same(a, b)


def test_different_seeds_differ():
    cfg = make_config()
    a, b = rollout(World(cfg), 1, steps=5), rollout(World(cfg), 2, steps=5)
    assert not np.array_equal(a[-1].ue_sinr_db, b[-1].ue_sinr_db)
    assert not np.array_equal(a[0].uav_position, b[0].uav_position)


def test_batched_worlds_are_deterministic_and_independent():
    cfg = make_config()
    a, b = rollout(World(cfg, 8), 3, steps=20), rollout(World(cfg, 8), 3, steps=20)
    for x, y in zip(a, b, strict=False):
        assert_same(x, y)
    assert len({tuple(p.ravel()) for p in a[0].uav_position}) == 8


def test_reset_without_seed_continues_the_generators():
    world = World(make_config())
    first = world.reset(seed=0)
    second = world.reset()
    assert not np.array_equal(first.uav_position, second.uav_position)
    again = World(make_config())
    again.reset(seed=0)
    assert np.array_equal(again.reset().uav_position, second.uav_position)


def test_switching_one_random_part_off_keeps_the_other_draws():
    on, off = make_config(), make_config(channel__fading=False)
    a, b = rollout(World(on), 4, steps=10), rollout(World(off), 4, steps=10)
    for x, y in zip(a, b, strict=False):
        assert np.array_equal(x.uav_position, y.uav_position)
        assert np.array_equal(x.ue_position, y.ue_position)
        assert np.array_equal(x.wind, y.wind)
    assert not np.array_equal(a[-1].ue_sinr_db, b[-1].ue_sinr_db)


def test_dead_reckoning_integrates_commanded_moves_only():
    cfg = make_config(wind="constant", observation__position_source="dead_reckoning")
    world = World(cfg)
    start = np.array([[0.0, 0.0], [0.0, 100.0], [0.0, -100.0]])
    step = world.reset(seed=0, uav_positions=start)
    action = np.array([[[0.0, 0.0]] * 3])  # 10 m east per step
    for _ in range(10):
        step = world.step(action)
    expected = start + 10 * action_to_move(action[0], cfg.uavs.r_max)
    np.testing.assert_allclose(step.uav_position_estimate[0], expected, atol=1e-9)
    assert np.abs(step.uav_position[0] - expected).max() > 10.0  # the wind moved them too
    obs_pos = step.observation[0, :, :2] * np.array([400.0, 600.0])
    np.testing.assert_allclose(obs_pos, expected, atol=1e-3)


def test_observations_within_bounds_and_drift_reports_wind():
    cfg = make_config(wind="constant", wind__ramp_steps=0)
    world = World(cfg, batch_size=4)
    step = world.reset(seed=0, uav_positions=np.zeros((3, 2)))
    step = world.step(np.zeros((4, 3, 2)) - [0, 1])  # no commanded move
    np.testing.assert_allclose(step.drift, 6.5)
    assert step.observation.dtype == np.float32
    assert (step.observation >= world.encoder.low).all() and (step.observation <= world.encoder.high).all()


def test_errors_leave_the_state_untouched():
    world = World(make_config())
    with pytest.raises(RuntimeError, match="before reset"):
        world.step(np.zeros((1, 3, 2)))
    world.reset(seed=0)
    before = world.position.copy()
    with pytest.raises(ValueError, match="shape"):
        world.step(np.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        world.step(np.full((1, 3, 2), np.nan))
    assert np.array_equal(world.position, before) and world.t == 0
    with pytest.raises(ValueError, match="inside the area"):
        world.reset(uav_positions=np.full((3, 2), 1e4))
    with pytest.raises(ValueError, match="batch_size"):
        World(make_config(), batch_size=0)


def test_step_after_the_episode_ended():
    world = World(make_config(max_cycles=2))
    world.reset(seed=0)
    world.step(np.zeros((1, 3, 2)))
    assert world.step(np.zeros((1, 3, 2))).truncated
    with pytest.raises(RuntimeError, match="after the episode ended"):
        world.step(np.zeros((1, 3, 2)))
