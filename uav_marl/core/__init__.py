"""The simulator core: physics and radio in plain numpy with a leading batch axis, no RL API.

The extensible parts live in registries by their config names (see ARCHITECTURE.md):
`ACTION_MAPPINGS`, `WIND_COUPLINGS`, `WIND_COMPONENTS`, `PATHLOSS_MODELS`, `LOS_MODES`,
`FADING_SAMPLERS` and `REWARD_KINDS`.
"""

from uav_marl.core.channel import FADING_SAMPLERS, LOS_MODES
from uav_marl.core.geometry import ACTION_MAPPINGS, ActionMapping, action_to_move, move_to_action
from uav_marl.core.mobility import WIND_COUPLINGS, UAVKinematics
from uav_marl.core.pathloss import PATHLOSS_MODELS, PathLossModel
from uav_marl.core.reward import REWARD_KINDS, team_reward
from uav_marl.core.streams import SEEDINGS, Stream
from uav_marl.core.wind import WIND_COMPONENTS, WindComponent, WindProfile, sample_wind, wind_profile
from uav_marl.core.world import STREAMS, Upcoming, World, WorldStep

__all__ = [
    "ACTION_MAPPINGS",
    "FADING_SAMPLERS",
    "LOS_MODES",
    "PATHLOSS_MODELS",
    "REWARD_KINDS",
    "SEEDINGS",
    "STREAMS",
    "WIND_COMPONENTS",
    "WIND_COUPLINGS",
    "ActionMapping",
    "PathLossModel",
    "Stream",
    "UAVKinematics",
    "Upcoming",
    "WindComponent",
    "WindProfile",
    "World",
    "WorldStep",
    "action_to_move",
    "move_to_action",
    "sample_wind",
    "team_reward",
    "wind_profile",
]
