"""Typed, frozen, validated configuration of the simulator (see `sections` for every field)."""

from uav_marl.config.fields import ConfigError
from uav_marl.config.io import (
    ENV_PRESETS,
    EVAL_SCENARIOS,
    SCENARIOS,
    WIND_PRESETS,
    atomic_write_text,
    config_from_dict,
    config_to_dict,
    hotspot_layout,
    load_config,
    make_config,
    read_mapping,
    save_config,
    scenario_config,
    section_from_dict,
    write_mapping,
)
from uav_marl.config.sections import (
    SECTIONS,
    ChannelConfig,
    EnvConfig,
    EpisodeConfig,
    HotspotConfig,
    MetricsConfig,
    ObservationConfig,
    RewardConfig,
    UAVConfig,
    WindConfig,
    WorldConfig,
)

__all__ = [
    "ENV_PRESETS", "EVAL_SCENARIOS", "SCENARIOS", "SECTIONS", "WIND_PRESETS", "ChannelConfig", "ConfigError",
    "EnvConfig", "EpisodeConfig", "HotspotConfig", "MetricsConfig", "ObservationConfig",
    "RewardConfig", "UAVConfig", "WindConfig", "WorldConfig", "atomic_write_text",
    "config_from_dict", "config_to_dict", "hotspot_layout", "load_config", "make_config",
    "read_mapping", "save_config", "scenario_config", "section_from_dict", "write_mapping",
]
