"""Registries: the config's built-in names are registered (a recipe or a test may add more), unknown
names are errors, and new entries registered from this file alone (wind component, path-loss model,
controller, action mapping) work everywhere without an edit elsewhere."""

from __future__ import annotations

import contextlib
import math
import typing
from typing import get_args

import numpy as np
import pytest

from uav_marl import ConfigError, World, make_config
from uav_marl.config import (
    ChannelConfig,
    Registry,
    RewardConfig,
    UAVConfig,
    UnknownNameError,
    WindConfig,
    did_you_mean,
)
from uav_marl.config.fields import switches
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.core import (
    ACTION_MAPPINGS,
    FADING_SAMPLERS,
    LOS_MODES,
    PATHLOSS_MODELS,
    REWARD_KINDS,
    WIND_COMPONENTS,
    WIND_COUPLINGS,
    ActionMapping,
    PathLossModel,
    WindComponent,
    action_to_move,
    move_to_action,
)
from uav_marl.core.pathloss import LogLinear
from uav_marl.core.wind import sample_wind, wind_profile
from uav_marl.core.world import memory_estimate
from uav_marl.evaluation import run_episodes
from uav_marl.train.algorithms import ALGORITHMS
from uav_marl.train.config import RunConfig


def literal_names(section: type, field: str) -> tuple[str, ...]:
    return get_args(typing.get_type_hints(section)[field])


@pytest.mark.parametrize(("registry", "section", "field"), [
    (PATHLOSS_MODELS, ChannelConfig, "model"),
    (LOS_MODES, ChannelConfig, "los"),
    (FADING_SAMPLERS, ChannelConfig, "fading_sampler"),
    (ACTION_MAPPINGS, UAVConfig, "action_mapping"),
    (WIND_COUPLINGS, UAVConfig, "wind_coupling"),
    (REWARD_KINDS, RewardConfig, "kind"),
    (ALGORITHMS, RunConfig, "algo"),
], ids=lambda x: x if isinstance(x, str) else "")
def test_the_config_fields_built_in_names_are_registered_first(registry, section, field):
    built_in = literal_names(section, field)
    assert tuple(registry)[:len(built_in)] == built_in  # names registered later follow
    assert registry.key == f"{section.section}.{field}"


def test_every_wind_switch_drives_a_component():
    assert tuple(WIND_COMPONENTS)[:4] == ("constant", "shear", "gust", "turbulence")
    assert all(WIND_COMPONENTS[name].switch == name for name in ("constant", "shear", "gust", "turbulence"))
    assert {component.switch for component in WIND_COMPONENTS.values()} == set(switches(WindConfig))


def test_a_wind_component_needs_a_wind_switch():
    for switch in ("updraft_test", "constant_speed", None):  # no such field, a magnitude, none
        with pytest.raises(ValueError, match="is not a WindConfig switch; allowed: constant, shear, gust"):
            WindComponent(_updraft, switch=switch)


def test_controllers_are_registered_under_their_names():
    assert tuple(CONTROLLERS)[:4] == ("static", "hover_oracle", "aoa_follow", "position_oracle")
    assert all(cls.name == name for name, cls in CONTROLLERS.items())


@pytest.mark.parametrize(("lookup", "message"), [
    (lambda: ACTION_MAPPINGS["polr"], "uavs.action_mapping: got 'polr'; allowed: 'polar', 'cartesian', 'disc'; "
                                      "did you mean 'polar'?"),
    (lambda: action_to_move(np.zeros(2), 20.0, "polr"), "did you mean 'polar'?"),
    (lambda: move_to_action(np.zeros(2), 20.0, "sphere"), "allowed: 'polar', 'cartesian', 'disc'"),
    (lambda: make_controller("hover", make_config()), "controller: got 'hover'; allowed: 'static', 'hover_oracle'"),
    (lambda: ALGORITHMS["ddpg"], "run.algo: got 'ddpg'; allowed: 'td3', 'ppo'"),
    (lambda: PATHLOSS_MODELS["umx"], "channel.model: got 'umx'; allowed: 'uma', 'uma_av'"),
    (lambda: PATHLOSS_MODELS["umx"], "did you mean 'uma'?"),
    (lambda: REWARD_KINDS[None], "reward.kind: got None; allowed: 'sigmoid'"),
])
def test_unknown_names_are_config_errors_naming_the_allowed_ones(lookup, message):
    with pytest.raises(ConfigError) as err:
        lookup()
    assert message in str(err.value)
    assert isinstance(err.value, KeyError) and isinstance(err.value, UnknownNameError)


@pytest.mark.parametrize(("section", "field", "name"), [
    ("channel", "model", "free_space"), ("channel", "los", "sometimes"), ("channel", "fading_sampler", "table"),
    ("uavs", "action_mapping", "spherical"), ("uavs", "wind_coupling", "rigid"), ("reward", "kind", "max"),
])
def test_an_unregistered_name_never_falls_through_to_a_default(section, field, name):
    config = make_config()
    part = getattr(config, section)
    object.__setattr__(part, field, name)  # past validation, as a stale or hand-built config would be
    with pytest.raises(ConfigError, match=f"{section}.{field}: got '{name}'"):
        World(config)


def test_registry_rules():
    registry: Registry[type] = Registry("test only", base=PathLossModel)
    with pytest.raises(TypeError, match="subclass of PathLossModel"):
        registry.register("bad", int)
    registry.register("uma", PATHLOSS_MODELS["uma"])
    with pytest.raises(ValueError, match="registered already"):
        registry.register("uma", PATHLOSS_MODELS["uma"])
    with pytest.raises(ConfigError, match="got 'umx'"):
        registry.unregister("umx")
    assert registry.get("nothing") is None and [1] not in registry and list(registry) == ["uma"]
    assert did_you_mean("gusty", ["gust", "shear"]) == "; did you mean 'gust'?" and did_you_mean("xyz", ["gust"]) == ""


# --- new entries, registered here only -------------------------------------------------------------

@contextlib.contextmanager
def registered(registry, name, entry):
    """`entry` under `name` in `registry` for the duration of the block."""
    registry.register(name, entry)
    try:
        yield
    finally:
        registry.unregister(name)


def _updraft(config, t, batch, rng, mean_dir):
    """A steady 1.5 m/s northerly breeze, and one draw of the wind generator."""
    rng.standard_normal()
    out = np.zeros((len(t), batch, 2))
    out[..., 1] = 1.5
    return out


@pytest.fixture
def updraft():
    """A component on the gust's switch (a new switch needs a `WindConfig` field: tests/test_recipes.py)."""
    with registered(WIND_COMPONENTS, "updraft_test", WindComponent(_updraft, switch="gust")):
        yield


def test_a_new_wind_component_moves_the_uavs_while_its_switch_is_on(updraft):
    for preset, wind in (("gust", 1.5), ("paper", None), ("none", 0.0), ("constant", None)):
        config = make_config(wind=preset, wind__gust_start=1000, wind__direction_deg=0.0)  # no gust itself
        world = World(config)
        world.reset(seed=0, uav_positions=np.zeros((3, 2)))
        step = world.step(move_to_action(np.zeros((1, 3, 2)), config.uavs.r_max))  # no commanded move
        breeze = world.wind_profile.updraft_test
        np.testing.assert_array_equal(breeze, np.broadcast_to([0.0, 1.5 if config.wind.gust else 0.0], breeze.shape))
        if wind is not None:
            np.testing.assert_allclose(step.wind, [[0.0, wind]])
            np.testing.assert_allclose(step.uav_position[0], [[0.0, wind]] * 3)
            np.testing.assert_allclose(step.drift, wind)
    assert wind_profile(make_config(wind="none").wind).updraft_test[0, 0].tolist() == [0.0, 1.5]


def test_a_new_wind_component_leaves_the_built_in_draws_unchanged():
    paper = make_config().wind
    without, memory_without = sample_wind(paper, 50, 2, np.random.default_rng(1)), memory_estimate(make_config(), 4)
    with registered(WIND_COMPONENTS, "updraft_test", WindComponent(_updraft, switch="turbulence")):
        with_it = sample_wind(paper, 50, 2, np.random.default_rng(1))
        assert memory_estimate(make_config(), 4) == memory_without + 256 * 4 * 2 * 8  # one more wind array
    np.testing.assert_array_equal(with_it.turbulence, without.turbulence)
    np.testing.assert_allclose(with_it.total - without.total, np.broadcast_to([0.0, 1.5], (50, 2, 2)))


class FreeSpaceModel(PathLossModel):
    """Friis free-space loss: 20 log10(d) + 20 log10(f_GHz) + 32.45 dB (d in m), always LoS."""

    def bind(self, config):
        self.los_near = self.los_far = self.nlos = LogLinear(20.0 * math.log10(config.channel.carrier_ghz) + 32.45,
                                                             20.0)

    def default_shadowing_std_db(self, config):
        return 0.0, 0.0

    def los_probability(self, d2d):
        return np.ones_like(d2d)


@pytest.fixture
def free_space():
    with registered(PATHLOSS_MODELS, "free_space_test", FreeSpaceModel):
        yield


def test_a_new_path_loss_model_is_a_valid_config_name_and_drives_the_radio(free_space):
    config = make_config("deterministic", n_uavs=1, hotspots__ues_per_hotspot=1, hotspots__radius=1e-6,
                         hotspots__speed=0.0, channel__model="free_space_test")
    assert isinstance(PathLossModel(config), FreeSpaceModel)
    step = World(config).reset(seed=0, uav_positions=np.array(config.hotspots.centres))
    pathloss = 20 * math.log10(98.5) + 20 * math.log10(2.0) + 32.45  # UAV 100 m right above a UE at 1.5 m
    snr_db = 43.0 - pathloss - (-114.0 + 10 * math.log10(5.0))
    assert step.ue_sinr_db[0, 0, 0] == pytest.approx(snr_db, abs=1e-9)
    with pytest.raises(ConfigError, match="'uma', 'uma_av', 'free_space_test'"):
        make_config(channel__model="free_spac")


def test_unregistered_names_are_refused_by_the_config_again():
    with registered(PATHLOSS_MODELS, "free_space_test", FreeSpaceModel):
        assert make_config(channel__model="free_space_test").channel.model == "free_space_test"
    with pytest.raises(ConfigError, match=r"channel\.model: got 'free_space_test'"):
        make_config(channel__model="free_space_test")


class EastController:
    """Full speed east, every step."""

    name = "east_test"

    def __init__(self, config):
        self.config = config

    def reset(self, world):
        pass

    def act(self, step):
        moves = np.zeros(step.uav_position.shape)
        moves[..., 0] = self.config.uavs.r_max
        return move_to_action(moves, self.config.uavs.r_max, self.config.uavs.action_mapping)


@pytest.fixture
def east():
    with registered(CONTROLLERS, "east_test", EastController):
        yield


def test_a_new_controller_is_made_by_name_and_evaluated(east):
    config = make_config(wind="none")
    assert "east_test" in CONTROLLERS
    _, [trajectory] = run_episodes(make_controller("east_test", config), config, "eval-a", record=True)
    np.testing.assert_allclose(np.diff(trajectory.uav_position[:5, 0, 0]), 20.0)  # from x = 0, 20 m per step
    assert trajectory.uav_position[-1, :, 0].max() == config.world.x_max  # and then held at the edge


def _half_move(a, r_max):
    return 0.5 * r_max * a


def _half_action(moves, r_max):
    return np.clip(2.0 * moves / r_max, -1.0, 1.0)


@pytest.fixture
def half_speed():
    with registered(ACTION_MAPPINGS, "half_test", ActionMapping(_half_move, _half_action)):
        yield


def test_a_new_action_mapping_is_a_valid_config_name_and_moves_the_uavs(half_speed):
    config = make_config(wind="none", uavs__action_mapping="half_test")
    world = World(config)
    world.reset(seed=0, uav_positions=np.zeros((3, 2)))
    step = world.step(np.array([[[1.0, 0.0], [0.0, -2.0], [0.5, 0.5]]]))  # out of range: clipped first
    np.testing.assert_allclose(step.move[0], [[10.0, 0.0], [0.0, -10.0], [5.0, 5.0]])
    np.testing.assert_allclose(step.uav_position[0], [[10.0, 0.0], [0.0, -10.0], [5.0, 5.0]])
    _, [static] = run_episodes(make_controller("static", config), config, "eval-b", record=True)
    assert np.array_equal(static.uav_position[0], static.uav_position[-1])  # the inverse serves the controllers
