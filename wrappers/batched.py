"""A native batched SB3 VecEnv: B worlds of the numpy core stepped in one call.

Two layouts over the same `World`:

- ``"centralized"``: num_envs = B; each environment is one world seen by one agent
  (observation and action of the centralized env, concatenated in agent order);
- ``"shared"``: num_envs = B x D; environment b D + d is UAV d of world b, for one policy
  shared by all UAVs (parameter sharing).

All worlds run in lockstep and end together at the time limit, when the VecEnv auto-resets
them, puts ``terminal_observation`` and ``TimeLimit.truncated`` in every info, and adds
``episode_metrics`` (episode means of reward, R_fair, sum throughput) and ``physics`` (the
final step's raw physics of the environment's world). Per-step physics in every info costs a
dict per environment per step, so it is opt-in (``info_physics=True``); ``physics(i)`` reads
it on demand. With B = 1 the observations and rewards are those of the ParallelEnv /
centralized env for the same seed. The batch is seeded from the first of SB3's per-environment
seeds.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from uav_marl.config import EnvConfig, make_config
from uav_marl.core import World, WorldStep, team_reward
from uav_marl.core.episode import EpisodeMetrics
from uav_marl.env import joint_spaces, reset_options

Layout = Literal["centralized", "shared"]


class BatchedVecEnv(VecEnv):
    """SB3 VecEnv over `World(batch_size=num_worlds)` (see the module docstring)."""

    def __init__(self, config: EnvConfig | Mapping[str, Any] | str | None = None, num_worlds: int = 1,
                 layout: Layout = "centralized", info_physics: bool = False, **overrides: Any) -> None:
        if layout not in ("centralized", "shared"):
            raise ValueError(f"layout: got {layout!r}; allowed: 'centralized', 'shared'")
        self.config = make_config(config, **overrides)
        self.world = World(self.config, batch_size=num_worlds)
        self.layout = layout
        self.info_physics = info_physics
        self.num_worlds = num_worlds
        self.n_uavs = self.config.n_uavs
        self.render_mode = None
        per_agent = gymnasium.spaces.Box(self.world.encoder.low, self.world.encoder.high, dtype=np.float32)
        if layout == "centralized":
            num_envs = num_worlds
            observation_space, action_space = joint_spaces(per_agent, self.n_uavs)
        else:
            num_envs = num_worlds * self.n_uavs
            observation_space = per_agent
            action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.episode_metrics = EpisodeMetrics(self.config.metrics)
        self.last_step: WorldStep | None = None
        super().__init__(num_envs, observation_space, action_space)

    def world_of(self, index: int) -> int:
        """The world that environment `index` belongs to."""
        return index if self.layout == "centralized" else index // self.n_uavs

    def _observations(self, step: WorldStep) -> np.ndarray:
        return step.observation.reshape(self.num_envs, -1)

    def _rewards(self, step: WorldStep) -> np.ndarray:
        if self.layout == "shared":
            return step.reward.reshape(-1).astype(np.float32)
        return team_reward(step.reward).astype(np.float32)

    def _reset_world(self, seed: int | None, options: Mapping[str, Any] | None) -> np.ndarray:
        options = reset_options(options, stacklevel=4)
        self.last_step = self.world.reset(seed=seed, uav_positions=options.get("uav_positions"))
        self.episode_metrics.reset()
        return self._observations(self.last_step)

    def reset(self) -> np.ndarray:
        observations = self._reset_world(self._seeds[0], self._options[0])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        actions = np.asarray(self._actions)
        expected = (self.num_envs, *self.action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions: got shape {actions.shape}; expected {expected}")
        step = self.world.step(actions.reshape(self.num_worlds, self.n_uavs, 2))
        self.last_step = step
        self.episode_metrics.add(step)
        observations, rewards = self._observations(step), self._rewards(step)
        physics = [step.physics(w) for w in range(self.num_worlds)] if self.info_physics or step.truncated else None
        infos: list[dict[str, Any]] = [{} if physics is None else {"physics": physics[self.world_of(i)]}
                                       for i in range(self.num_envs)]
        if step.truncated:
            means = self.episode_metrics.means()
            for i, info in enumerate(infos):
                w = self.world_of(i)
                info["terminal_observation"] = observations[i]
                info["TimeLimit.truncated"] = True
                info["episode_metrics"] = {k: float(v[w]) for k, v in means.items()}
            observations = self._reset_world(None, {})
            self.reset_infos = [{} for _ in range(self.num_envs)]
        return observations, rewards, np.full(self.num_envs, step.truncated), infos

    def physics(self, index: int) -> dict[str, Any]:
        """Raw physics of the world of environment `index` now (after an auto-reset: the new
        episode's first state; the final step's physics is in that step's infos)."""
        return self.last_step.physics(self.world_of(index))

    def get_sim_state(self) -> dict[str, Any]:
        """Everything the next steps depend on (world and generators), for exact checkpoints."""
        return {"world": self.world, "last_step": self.last_step, "episode_metrics": self.episode_metrics,
                "seeds": list(self._seeds), "options": list(self._options)}

    def set_sim_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `get_sim_state` returned."""
        self.world, self.last_step, self.episode_metrics = state["world"], state["last_step"], state["episode_metrics"]
        self._seeds, self._options = list(state["seeds"]), list(state["options"])

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        # One simulator serves every index: attributes are those of this batched env.
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)  # every index shares this one object

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        """Calls the method once (every index shares this object) and gives each index the result."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
