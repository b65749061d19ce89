"""The training algorithms, each one registered object that owns what it knows (SPEC section 8).

An `Algorithm` in `ALGORITHMS`, under the name ``run.algo`` gives, holds its hyperparameter
section (every registered one is a section of every TrainConfig, and its fields are the CLI's
``--<section>.*`` flags), its checks against the run, how it is built and which SB3 class loads
it, its training cycle, how many gradient updates a model made, whether it is off-policy (a
checkpoint then keeps its replay buffer), what else a checkpoint keeps for it, its texts for
tables and reports, and what its wall-clock grows with (`CostBasis`).

- `td3`: the paper's TD3 (`TD3`, `TD3Config`); its SB3 side, `PaperTD3`, in `td3_model`.
- `ppo`: the paper's PPO (`PPO`, `PPOConfig`); its SB3 side, `PaperPPO`, in `ppo_model`.
- `mappo`, `ippo`, `maddpg`, `masac`: BenchMARL's (`benchmarl`; the `marl` extra), trained by
  `uav_marl.train.benchmarl_learner` on the TorchRL env.

The modules named here import no torch: reading a config never loads it. A new algorithm (e.g.
SAC) is a module beside these, imported and registered below (ARCHITECTURE.md has the recipe).
"""

from uav_marl.train.algorithms.base import (
    ALGORITHMS,
    PRECISIONS,
    Algorithm,
    CostBasis,
    OffPolicy,
    Precision,
    algorithm_of,
    build_model,
    learn_cadence,
    update_cadence,
)
from uav_marl.train.algorithms.benchmarl import IPPO, MADDPG, MAPPO, MASAC
from uav_marl.train.algorithms.ppo import PPO, PPOConfig
from uav_marl.train.algorithms.td3 import TD3, ExplorationSchedule, TD3Config

ALGORITHMS.register("td3", TD3())
ALGORITHMS.register("ppo", PPO())
for _algorithm in (MAPPO(), IPPO(), MADDPG(), MASAC()):
    ALGORITHMS.register(_algorithm.benchmarl_name, _algorithm)
del _algorithm

__all__ = [
    "ALGORITHMS", "PPO", "PRECISIONS", "TD3", "Algorithm", "CostBasis", "ExplorationSchedule", "OffPolicy",
    "PPOConfig", "Precision", "TD3Config", "algorithm_of", "build_model", "learn_cadence", "update_cadence",
]
