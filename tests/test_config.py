"""Config: defaults, presets, overrides, strict round trips and clear errors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from uav_marl.config import (
    ENV_PRESETS,
    WIND_PRESETS,
    ConfigError,
    EnvConfig,
    WindConfig,
    config_from_dict,
    config_to_dict,
    load_config,
    make_config,
    save_config,
    scenario_config,
    wind_switches,
)
from uav_marl.config.fields import switches


def test_defaults_are_the_papers_values():
    cfg = EnvConfig()
    assert (cfg.world.x_min, cfg.world.x_max, cfg.world.y_min, cfg.world.y_max) == (-400, 400, -600, 600)
    assert cfg.hotspots.centres == ((-350, -550), (350, 0), (-350, 550))
    assert (cfg.hotspots.ues_per_hotspot, cfg.hotspots.speed, cfg.hotspots.ue_height) == (10, 10, 1.5)
    assert (cfg.uavs.height, cfg.uavs.r_max, cfg.uavs.mass, cfg.uavs.initial_speed) == (100, 20, 2.5, 10)
    assert (cfg.wind.constant_speed, cfg.wind.turbulence_std, cfg.wind.shear_amplitude) == (6.5, 1.5, 1.0)
    assert (cfg.wind.shear_period, cfg.wind.gust_peak, cfg.wind.gust_start, cfg.wind.gust_duration) == (180, 2.5, 80, 8)
    assert (cfg.channel.carrier_ghz, cfg.channel.bandwidth_mhz, cfg.channel.tx_power_dbm) == (2.0, 5.0, 43.0)
    assert (cfg.channel.noise_dbm_per_mhz, cfg.channel.n_prb, cfg.channel.rician_k_db) == (-114.0, 25, 9.0)
    assert (cfg.reward.slope, cfg.reward.midpoint, cfg.episode.max_steps) == (0.25, 20.0, 256)
    assert cfg.n_uavs == 3 and cfg.n_ues == 30


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        EnvConfig().wind.constant_speed = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("name", sorted(WIND_PRESETS))
def test_wind_presets_turn_on_what_they_name_and_every_other_switch_off(name):
    expected = {"none": set(), "paper": {"constant", "shear", "gust", "turbulence"}}.get(name, {name})
    assert WIND_PRESETS[name] == expected
    for before in ("paper", "none"):  # whatever was on before
        wind = make_config(make_config(wind=before), wind=name).wind
        assert {c for c in switches(WindConfig) if getattr(wind, c)} == expected
        assert wind_switches(name) == {c: c in expected for c in switches(WindConfig)}


def test_wind_presets_name_only_wind_switches(monkeypatch):
    monkeypatch.setitem(WIND_PRESETS, "calm", frozenset({"none", "constant_speed"}))
    with pytest.raises(ConfigError, match="wind preset 'calm': got constant_speed, none; allowed: the wind "
                                          "switches constant, shear, gust, turbulence"):
        make_config(wind="calm")
    with pytest.raises(ConfigError, match=r"wind: unknown preset 'gusty'; allowed: none, .*did you mean 'gust'"):
        make_config(wind="gusty")


@pytest.mark.parametrize("name", sorted(ENV_PRESETS))
def test_env_presets_build(name):
    assert isinstance(make_config(name), EnvConfig)


def test_overrides_in_every_form():
    cfg = make_config(channel={"model": "uma_av"}, wind__constant_speed=3.0, max_cycles=64,
                      **{"observation.history": 2})
    assert cfg.channel.model == "uma_av" and cfg.wind.constant_speed == 3.0
    assert cfg.episode.max_steps == 64 and cfg.observation.history == 2
    assert make_config(make_config(wind="gust"), reward__kind="r_fair").wind.gust


def test_n_uavs_layout_matches_paper_for_three():
    assert make_config(n_uavs=3) == EnvConfig()
    four = make_config(n_uavs=4)
    assert four.n_uavs == 4 and len(four.episode.eval_a_starts) == 4 and len(four.episode.eval_b_starts) == 4


def test_scenarios_fix_start_and_wind_direction():
    cfg = scenario_config(EnvConfig(), "eval-b")
    assert cfg.episode.start == "eval-b" and cfg.wind.direction_deg == cfg.episode.eval_wind_direction_deg
    assert scenario_config(EnvConfig(), "random").wind.direction_deg is None


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_file_round_trip(tmp_path, suffix):
    cfg = make_config("gps_denied", wind="gust", n_uavs=2, channel__shadowing_std_los_db=3.0)
    path = tmp_path / f"config{suffix}"
    save_config(cfg, path)
    assert load_config(path) == cfg
    assert make_config(path) == cfg
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_dict_round_trip_keeps_points_as_tuples():
    cfg = config_from_dict(config_to_dict(EnvConfig()))
    assert isinstance(cfg.hotspots.centres, tuple) and isinstance(cfg.hotspots.centres[0], tuple)


BAD_CONFIGS = [
    ({"hotspots__speed": -1.0}, "hotspots.speed: got -1; allowed: a finite number >= 0"),
    ({"hotspots__ues_per_hotspot": 0}, "hotspots.ues_per_hotspot: got 0; allowed: an integer >= 1"),
    ({"channel__tx_power_dbm": math.nan}, "channel.tx_power_dbm: got nan; allowed: a finite number"),
    ({"wind__constant_speed": math.inf}, "wind.constant_speed: got inf; allowed: a finite number"),
    ({"hotspots": {"spead": 1.0}}, "unknown key 'hotspots.spead'; did you mean 'speed'?"),
    ({"chanel": {}}, "unknown key 'chanel'; did you mean 'channel'?"),
    ({"episode__eval_a_starts": [(0, 900), (0, 0), (0, -180)]},
     "episode.eval_a_starts[0]: got (0.0, 900.0); allowed: a point inside the area"),
    ({"uavs__r_max": 0.0}, "uavs.r_max: got 0; allowed: a finite number > 0"),
    ({"uavs__r_max": -5.0}, "uavs.r_max: got -5; allowed: a finite number > 0"),
    ({"world__x_max": -500.0}, "world.x_max: got -500; allowed: greater than world.x_min = -400"),
    ({"world__dt": 0.0}, "world.dt: got 0; allowed: a finite number > 0"),
    ({"wind__turbulence_alpha": 1.0}, "wind.turbulence_alpha: got 1; allowed: a finite number >= 0 and < 1"),
    ({"observation__history": 0}, "observation.history: got 0; allowed: an integer >= 1"),
    ({"observation__history": 2.5}, "observation.history: got 2.5; expected an integer"),
    ({"channel__n_prb": 0}, "channel.n_prb: got 0; allowed: an integer >= 1"),
    ({"channel__model": "umi"}, "channel.model: got 'umi'; allowed: 'uma', 'uma_av'"),
    ({"channel__carrier_ghz": 1.0}, "channel.carrier_ghz: got 1; allowed for model 'uma': 2 to 6 GHz"),
    ({"uavs__height": 5.0}, "uavs.height: got 5; allowed: a finite number >= 10"),
    ({"channel__model": "uma_av", "uavs__height": 20.0}, "uavs.height: got 20; allowed for channel.model 'uma_av'"),
    ({"hotspots__radius": 700.0}, "hotspots.radius: got 700; allowed: less than half the area's shorter side"),
    ({"hotspots__centres": [(390.0, 0.0)] * 3}, "hotspots.centres[0]: got (390.0, 0.0); allowed: a point whose"),
    ({"hotspots__centres": "abc"}, "hotspots.centres: got 'abc'; expected a list of finite [x, y] points"),
    ({"reward__kind": "max"}, "reward.kind: got 'max'; allowed: 'sigmoid', 'r_fair', 'sum_rate', 'local'"),
    ({"reward__slope": 0.0}, "reward.slope: got 0; allowed: a finite number > 0"),
    ({"channel__fading": "yes"}, "channel.fading: got 'yes'; expected true or false"),
    ({"episode__max_steps": 0}, "episode.max_steps: got 0; allowed: an integer >= 1"),
    ({"episode__start": "eval-c"}, "episode.start: got 'eval-c'; allowed: 'random', 'eval-a', 'eval-b'"),
    ({"wind": "gusty"}, "wind: unknown preset 'gusty'; allowed: none, constant"),
    ({"n_uavs": 0}, "n_uavs: got 0; allowed: an integer from 1 to 16"),
    ({"metrics__rate_floor_mbps": 0.0}, "metrics.rate_floor_mbps: got 0; allowed: a finite number > 0"),
    ({"wind__gust_duration": 0}, "wind.gust_duration: got 0; allowed: an integer >= 1"),
    ({"observation__position_source": "lidar"}, "observation.position_source: got 'lidar'; allowed: 'gps'"),
]


@pytest.mark.parametrize(("overrides", "message"), BAD_CONFIGS, ids=[m.split(":")[0] for _, m in BAD_CONFIGS])
def test_bad_configs_name_field_value_and_allowed(overrides, message):
    with pytest.raises(ConfigError) as err:
        make_config(**overrides)
    assert message in str(err.value)


def test_bad_base_config_and_file_type(tmp_path):
    with pytest.raises(ConfigError, match="preset name"):
        make_config("no-such-preset")
    bad = tmp_path / "c.toml"
    bad.write_text("")
    with pytest.raises(ConfigError, match="unknown config file type"):
        load_config(bad)
    broken = tmp_path / "c.yaml"
    broken.write_text("wind: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(broken)
