"""Parameter sharing through SuperSuit, adapted to stable-baselines3.

`supersuit_vec_env` builds ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(env), n)``: every
UAV of every copy is one SB3 environment (num_envs = n_worlds x agents), all served by one
policy. SuperSuit's own SB3 wrapper loses two things SB3 needs (SPEC section 8), which the
adapter restores:

- ``seed()``: SuperSuit's ConcatVecEnv has none, so ``TD3(..., seed=s)`` raised
  AttributeError. Seeds are kept and passed to the next reset (SuperSuit seeds copy i with
  seed + i), because SuperSuit rebuilds EzPickle envs from their kwargs and a reset before
  vectorizing would be lost.
- ``TimeLimit.truncated``: SuperSuit merges truncation into done, so SB3 would treat the
  256-step time limit as a terminal state and never bootstrap there.

SuperSuit also merges the next episode's reset info over the final step's info; the adapter
puts the final step's physics back (the reset info goes to ``reset_infos``, as in SB3), with
``episode_metrics`` (the episode means, from the ParallelEnv's flat ``episode_*`` keys) as the
trainer reads it from every SB3 VecEnv at the time limit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import supersuit
from stable_baselines3.common.vec_env import VecEnv

from uav_marl.config import EnvConfig
from uav_marl.env import UAVParallelEnv, episode_metrics_from


class SuperSuitVecEnv(VecEnv):
    """SB3 VecEnv over a SuperSuit ConcatVecEnv of MarkovVectorEnvs (gymnasium base class)."""

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self.parallel_envs = [sub.par_env for sub in venv.vec_envs]
        self.agents_per_env = venv.vec_envs[0].num_envs
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)

    def _target(self, index: int) -> UAVParallelEnv:
        return self.parallel_envs[index // self.agents_per_env]

    def reset(self) -> np.ndarray:
        observations, self.reset_infos = self.venv.reset(seed=self._seeds[0], options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        observations, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        terminations, truncations = terminations.astype(bool), truncations.astype(bool)
        dones = terminations | truncations
        for i in np.flatnonzero(dones):
            env = self._target(i)
            agent = env.possible_agents[i % self.agents_per_env]
            self.reset_infos[i] = {k: v for k, v in infos[i].items() if k != "terminal_observation"}
            final = env.terminal_infos[agent]
            infos[i] = {**final, "episode_metrics": episode_metrics_from(final),
                        "terminal_observation": infos[i]["terminal_observation"],
                        "TimeLimit.truncated": bool(truncations[i] and not terminations[i])}
        return observations, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self._target(i), attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._get_indices(indices):
            setattr(self._target(i), attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        """Calls the method once per ParallelEnv copy involved; each index gets its copy's result."""
        indices = list(self._get_indices(indices))
        results = {}
        for i in indices:
            copy = i // self.agents_per_env
            if copy not in results:
                results[copy] = getattr(self.parallel_envs[copy], method_name)(*method_args, **method_kwargs)
        return [results[i // self.agents_per_env] for i in indices]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def supersuit_vec_env(config: EnvConfig | Mapping[str, Any] | str | None = None, num_worlds: int = 1,
                      **overrides: Any) -> SuperSuitVecEnv:
    """SB3 VecEnv with one environment per UAV of `num_worlds` ParallelEnv copies (SuperSuit).

    Keyword arguments are those of `uav_marl.parallel_env`; ``observation__agent_id=True`` adds
    the agent one-hot that lets a shared policy tell the UAVs apart.
    """
    parallel = UAVParallelEnv(config, **overrides)
    markov = supersuit.pettingzoo_env_to_vec_env_v1(parallel)
    concat = supersuit.concat_vec_envs_v1(markov, num_worlds, num_cpus=0, base_class="gymnasium")
    return SuperSuitVecEnv(concat)
