"""The simulator core: physics and radio in plain numpy with a leading batch axis, no RL API."""

from uav_marl.core.geometry import action_to_move, move_to_action
from uav_marl.core.wind import WindProfile, sample_wind, wind_profile
from uav_marl.core.world import STREAMS, World, WorldStep

__all__ = [
           "STREAMS",
           "WindProfile",
           "World",
           "WorldStep",
           "action_to_move",
           "move_to_action",
           "sample_wind",
           "wind_profile",
]
