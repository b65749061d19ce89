"""uav-marl: wind-resilient UAV-BS positioning as a PettingZoo / gymnasium / SB3 environment.

Faces over one numpy core (`uav_marl.core.World`):

- `parallel_env(...)` / `env(...)`: PettingZoo Parallel / AEC, one agent per UAV-BS;
- `gymnasium.make("uav_marl/Centralized-v0", ...)`: the paper's centralized single agent;
- `uav_marl.wrappers.BatchedVecEnv` and `supersuit_vec_env`: SB3 VecEnvs for batched and
  parameter-shared training.
"""

import gymnasium
import pettingzoo

import uav_marl.messages  # noqa: F401 - the `uav_marl` logger's stderr handler
from uav_marl.config import ConfigError, EnvConfig, load_config, make_config, save_config
from uav_marl.core import World
from uav_marl.env import UAVParallelEnv, env, parallel_env

__version__ = "0.1.0"

CENTRALIZED_ID = "uav_marl/Centralized-v0"
PARALLEL_ID = "uav_marl/UAVBS-v0"

if CENTRALIZED_ID not in gymnasium.registry:
    gymnasium.register(CENTRALIZED_ID, entry_point="uav_marl.wrappers.centralized:CentralizedEnv")
if hasattr(pettingzoo, "register") and PARALLEL_ID not in pettingzoo.parallel_registry:
    # PettingZoo >= 1.28 has a registry; its `make` passes max_cycles, which the env accepts.
    pettingzoo.register("parallel", PARALLEL_ID, entry_point="uav_marl.env:parallel_env")
    pettingzoo.register("aec", PARALLEL_ID, entry_point="uav_marl.env:env")

__all__ = ["CENTRALIZED_ID", "PARALLEL_ID", "ConfigError", "EnvConfig", "UAVParallelEnv", "World",
           "__version__", "env", "load_config", "make_config", "parallel_env", "save_config"]
