"""Typed, frozen, validated configuration of the simulator (see `sections` for every field).

Also the project's small shared helpers of this layer: `did_you_mean`, `Registry` (names ->
implementations, consulted by validation), the atomic writers `atomic_path` / `atomic_write_text` and
a file's `sha256`.
"""

from uav_marl.config.fields import ConfigError, did_you_mean, is_integer
from uav_marl.config.io import (
    ENV_PRESETS,
    EVAL_SCENARIOS,
    SCENARIOS,
    WIND_PRESETS,
    UniqueKeyLoader,
    atomic_path,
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
    sha256,
    unique_pairs,
    wind_switches,
    write_mapping,
)
from uav_marl.config.registry import Registry, UnknownNameError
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
    "ENV_PRESETS",
    "EVAL_SCENARIOS",
    "SCENARIOS",
    "SECTIONS",
    "WIND_PRESETS",
    "ChannelConfig",
    "ConfigError",
    "EnvConfig",
    "EpisodeConfig",
    "HotspotConfig",
    "MetricsConfig",
    "ObservationConfig",
    "Registry",
    "RewardConfig",
    "UAVConfig",
    "UniqueKeyLoader",
    "UnknownNameError",
    "WindConfig",
    "WorldConfig",
    "atomic_path",
    "atomic_write_text",
    "config_from_dict",
    "config_to_dict",
    "did_you_mean",
    "hotspot_layout",
    "is_integer",
    "load_config",
    "make_config",
    "read_mapping",
    "save_config",
    "scenario_config",
    "section_from_dict",
    "sha256",
    "unique_pairs",
    "wind_switches",
    "write_mapping",
]
