"""The global state (`uav_marl.core.state`): its content decodes back to the true physics, its
bounds hold over random rollouts of many configs, and it is bit for bit the same per seed."""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl import env as aec_env
from uav_marl import parallel_env
from uav_marl.config import make_config
from uav_marl.core import World
from uav_marl.core.state import state_layout

BOUNDED = {
    "paper-without-turbulence": {"wind__turbulence": False},
    "constant-1uav": {"wind": "constant", "n_uavs": 1, "wind__ramp_steps": 0},
    "gust-peak-at-its-cap-2uav": {"wind": "gust", "n_uavs": 2, "wind__gust_peak": 50.0, "wind__gust_start": 3},
    "all-deterministic-at-their-caps-4uav": {
        "wind": "paper", "wind__turbulence": False, "n_uavs": 4, "wind__constant_speed": 50.0,
        "wind__shear_amplitude": 50.0, "wind__shear_period": 8.0, "wind__gust_peak": 50.0, "wind__gust_start": 2,
        "wind__ramp_steps": 0, "uavs__action_mapping": "cartesian"},
    "drag-fast-start-heavy": {"uavs__wind_coupling": "drag", "uavs__initial_speed": 100.0, "uavs__mass": 1000.0,
                              "wind": "constant", "wind__constant_speed": 50.0},
    "drag-short-dt-disc": {"uavs__wind_coupling": "drag", "world__dt": 0.1, "uavs__action_mapping": "disc",
                           "hotspots__speed": 100.0},
    "fast-hotspots-no-wind": {"wind": "none", "hotspots__speed": 100.0, "uavs__r_max": 1000.0},
    "static-hotspots-gps-denied": {"hotspots__speed": 0.0, "observation__position_source": "dead_reckoning",
                                   "wind__turbulence": False},
}
"""Configs without turbulence, many at the bounds' edges: no entry may need the clip."""


def rollout(config, seed, batch=4, steps=None):
    """(world, step) after reset and every step of random actions (saturated half the time)."""
    world = World(config, batch_size=batch)
    rng = np.random.default_rng(seed)
    step = world.reset(seed=seed)
    yield world, step
    for _ in range(steps or world.max_steps):
        actions = rng.uniform(-1, 1, (batch, world.n_uavs, 2))
        if rng.random() < 0.5:
            actions = np.sign(actions)
        step = world.step(actions)
        yield world, step


@pytest.mark.parametrize("name", list(BOUNDED))
def test_the_state_decodes_to_the_true_physics_without_clipping(name):
    config = make_config(None, max_cycles=48, **BOUNDED[name])
    layout = state_layout(config)
    low, high = np.array([config.world.x_min, config.world.y_min]), np.array([config.world.x_max, config.world.y_max])
    area_centre, half = (low + high) / 2, (high - low) / 2
    dt = config.world.dt
    for world, step in rollout(config, seed=4):
        state = world.state(step)
        batch, d = step.uav_position.shape[:2]
        assert state.dtype == np.float32 and state.shape == (batch, 8 * d + 3)
        assert (state >= layout.low).all() and (state <= layout.high).all()
        unpack = {name: state[:, getattr(layout, name)].astype(np.float64).reshape(batch, -1, 2)
                  for name in ("uav_position", "uav_velocity", "hotspot_centre", "hotspot_velocity", "wind")}
        velocity = (world.kinematics.velocity if config.uavs.wind_coupling == "drag"
                    else step.move / dt + step.wind[:, None])
        ahead = min(step.t, world.max_steps - 1)  # the step from t (the last one at the end)
        expected = {
            "uav_position": (step.uav_position - area_centre) / half,
            "uav_velocity": velocity / layout.uav_speed,
            "hotspot_centre": (step.hotspot_centre - area_centre) / half,
            "hotspot_velocity": (world.tracks[ahead + 1] - world.tracks[ahead])[None] / dt / layout.hotspot_speed,
            "wind": world.wind[ahead][:, None] / layout.wind_speed,
        }
        for key, value in expected.items():
            assert np.abs(value).max() <= 1.0 + 1e-9, key  # the bound holds before any clip
            np.testing.assert_allclose(unpack[key], np.broadcast_to(value, unpack[key].shape), atol=1e-6,
                                       err_msg=key)
        assert state[0, layout.time] == np.float32(step.t / world.max_steps)


@pytest.mark.parametrize("overrides", [{}, {"wind": "turbulence", "wind__turbulence_std": 50.0, "n_uavs": 2},
                                       {"uavs__wind_coupling": "drag", "n_uavs": 4},
                                       {"wind": "turbulence", "observation__position_source": "dead_reckoning",
                                        "n_uavs": 1}])
def test_the_state_stays_in_its_space_over_random_rollouts(overrides):
    env = parallel_env(**overrides)
    rng = np.random.default_rng(1)
    for seed in (0, 1):
        env.reset(seed=seed)
        assert env.state_space.contains(env.state())
        while env.agents:
            env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            state = env.state()
            assert env.state_space.contains(state) and np.isfinite(state).all()


def test_the_state_is_bit_for_bit_the_same_for_the_same_seed():
    def states(seed):
        env = parallel_env(wind="paper", uavs__wind_coupling="drag", max_cycles=40)
        rng = np.random.default_rng(3)
        env.reset(seed=seed)
        out = [env.state()]
        while env.agents:
            env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            out.append(env.state())
        return np.stack(out)

    first, second = states(7), states(7)
    assert first.dtype == np.float32 and first.tobytes() == second.tobytes()
    assert not np.array_equal(first, states(8))
    batched = [state for world, step in rollout(make_config(None, max_cycles=12), seed=5, batch=3)
               for state in [world.state(step)]]
    again = [world.state(step) for world, step in rollout(make_config(None, max_cycles=12), seed=5, batch=3)]
    assert all(a.tobytes() == b.tobytes() for a, b in zip(batched, again, strict=True))


def test_the_aec_face_forwards_the_state():
    aec, par = aec_env(n_uavs=2), parallel_env(n_uavs=2)
    assert aec.state_space == par.state_space and par.state_space.shape == (19,)
    aec.reset(seed=3)
    par.reset(seed=3)
    np.testing.assert_array_equal(aec.state(), par.state())


def test_state_before_reset_and_from_a_stale_step():
    with pytest.raises(RuntimeError, match="call reset"):
        parallel_env().state()
    world = World(make_config(None), batch_size=2)
    first = world.reset(seed=0)
    world.step(np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="world is at step 1"):
        world.state(first)
