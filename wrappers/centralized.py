"""# Centralized single-agent env: the paper's setting

One agent controls every UAV-BS: the observation is the agents' observations concatenated in
agent order and the action the agents' actions concatenated (2 numbers per UAV).

| | |
|---|---|
| Make | `gymnasium.make("uav_marl/Centralized-v0", **overrides)` (after `import uav_marl`) |
| Action space | `Box(-1, 1, (2 D,), float32)`, D = number of UAVs (3) |
| Observation space | `Box(-1, 1, (12 D,), float32)` |
| Reward | the team reward (the mean over agents for `reward.kind="local"`) |
| Episode end | truncation after `episode.max_steps` steps; never termination |
| Info | the step's raw physics (see `WorldStep.physics`) |

All keyword arguments are those of `uav_marl.parallel_env`; `reset` options and their policy
(unknown keys are ignored with a warning) are the ParallelEnv's.

### Version History

* v0: the ParallelEnv ``uav_marl/UAVBS-v0`` as one agent (its version history applies).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle

from uav_marl.config import EnvConfig
from uav_marl.core import team_reward
from uav_marl.env import UAVParallelEnv, joint_spaces


class CentralizedEnv(gymnasium.Env, EzPickle):
    """The ParallelEnv seen as one gymnasium agent (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {**UAVParallelEnv.metadata, "name": "uav_marl_centralized_v0"}

    def __init__(self, config: EnvConfig | Mapping[str, Any] | str | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        EzPickle.__init__(self, config, render_mode, **overrides)
        self.parallel = UAVParallelEnv(config, render_mode=render_mode, **overrides)
        self.config = self.parallel.config
        self.render_mode = render_mode
        self.agents = self.parallel.possible_agents
        self.observation_space, self.action_space = joint_spaces(self.parallel.observation_space(self.agents[0]),
                                                                 len(self.agents))

    def _flatten(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([observations[a] for a in self.agents])

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        observations, infos = self.parallel.reset(seed=seed, options=options)
        return self._flatten(observations), infos[self.agents[0]]

    def step(self, action: np.ndarray):
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action: got shape {action.shape}; expected {self.action_space.shape} "
                             f"(2 numbers per UAV, in the order {self.agents})")
        per_agent = {a: action[2 * d:2 * d + 2] for d, a in enumerate(self.agents)}
        observations, _, _, truncations, infos = self.parallel.step(per_agent)
        reward = float(team_reward(self.parallel.last_step.reward)[0])
        return self._flatten(observations), reward, False, truncations[self.agents[0]], infos[self.agents[0]]

    def render(self) -> np.ndarray | None:
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()
