"""# UAV-BS wind resilience: the decentralized PettingZoo face

Three UAV-mounted base stations hover at 100 m over three moving hotspots of first
responders; wind pushes them off station. Each UAV-BS is an agent that sees only its own
position history, the mean SINR of its UEs and their angle-of-arrival statistics, and all
agents share the paper's fairness reward.

| | |
|---|---|
| Import | `from uav_marl import parallel_env` (AEC: `uav_marl.env`) |
| Registry | `pettingzoo.make("parallel", "uav_marl/UAVBS-v0")` where PettingZoo has a registry |
| Actions | Continuous |
| Parallel API | Yes |
| Agents | `['uav_0', 'uav_1', 'uav_2']` (one per hotspot; `n_uavs=` changes it) |
| Action space | `Box(-1, 1, (2,), float32)`: heading in [-180, 180) deg and distance in [0, r_max] |
| Observation space | `Box(-1, 1, (12,), float32)`: 4 past positions, mean SINR, AoA mean (cos, sin), AoA spread |
| State space | `Box(-1, 1, (8 D + 3,), float32)` (time in [0, 1]): the true world for centralized critics |
| Reward | team: `1 / (1 + exp(-0.25 (R_fair - 20)))` to every agent (see `reward.kind` for others) |
| Episode end | truncation after `episode.max_steps` = 256 steps; never termination |
| Info | the step's raw physics (`WorldStep.physics`) and the episode means so far: fixed keys (below) |
| Render modes | `human`, `rgb_array` (top-down view) |

Arguments: ``parallel_env(config=None, render_mode=None, **overrides)`` where `config` and
`overrides` are those of `uav_marl.config.make_config` (e.g. ``wind="gust"``,
``channel__model="uma_av"``, ``n_uavs=4``, ``max_cycles=64``).

The state, per quantity (D = number of UAVs; `uav_marl.core.state` derives each scale from the
config and says why it holds):

| slice | quantity | why a critic needs it |
|---|---|---|
| `[0, 2D)` | true UAV positions, scaled by the area | the observation holds dead-reckoned ones when GPS is denied |
| `[2D, 4D)` | UAV ground velocities (m/s, scaled) | the drag coupling carries them into the next step |
| `[4D, 6D)` | hotspot centres, scaled by the area | what R_fair depends on; agents see them only through AoA and SINR |
| `[6D, 8D)` | hotspot velocities over the next step | where the hotspots go |
| `[8D, 8D + 2)` | the wind that acts during the next step | what pushes the UAVs off station; no agent observes it |
| `8D + 2` | t / episode.max_steps | the time left before truncation |

Info: every agent's info has the same keys, shapes and numeric types at reset and at every step
(TorchRL builds its specs from the reset infos): `t`, the `PHYSICS_FIELDS` of `WorldStep` and the
episode means over the transitions so far, `episode_reward`, `episode_r_fair` and
`episode_sum_throughput_mbps` (0 at reset). The final step's are the episode's means (also
`env.episode_metrics.means()`); `wrappers.supersuit_vec_env` turns them into SB3's nested
`episode_metrics` at the time limit (the batched VecEnv computes its own).

`reset(options=...)` accepts ``{"uav_positions": array (D, 2)}`` to start from given positions;
other keys are ignored with a warning (`reset_options`: the one policy of every face), except
PettingZoo's API-test probe ``{"options": 1}``, which is ignored silently.

### Version History

* v0: the paper's setting (SPEC.md): 3 UAV-BSs and hotspots in an 800 m x 1200 m area, four wind
  components, TR 36.814 UMa (TR 36.777 UMa-AV optional), 12-float observations, polar actions
  (cartesian and disc optional), the team sigmoid of R_fair, 256-step truncated episodes. All
  three faces (``uav_marl/UAVBS-v0``, ``uav_marl/Centralized-v0``, the VecEnvs) share it; a
  change of dynamics, spaces or reward for the same arguments will get a new version.
  Later v0 (same dynamics): `state()` and `state_space` added; the infos keep fixed keys (the
  final step's nested `episode_metrics` became the flat `episode_*` keys of every step).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any, ClassVar, NoReturn

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from uav_marl.config import EnvConfig, make_config
from uav_marl.core import World, WorldStep
from uav_marl.core.arrays import real_array
from uav_marl.core.episode import BASIC_METRICS, EpisodeMetrics
from uav_marl.core.state import state_layout

RESET_OPTIONS = ("uav_positions",)
"""The `reset` options every face understands."""
PETTINGZOO_PROBE = {"options": 1}
"""What PettingZoo's API tests pass to check that `reset` takes options; not a user's request."""
EPISODE_INFO_KEYS = {name: f"episode_{name}" for name in BASIC_METRICS}
"""The info key of each episode mean (`EpisodeMetrics` name -> flat key)."""


def reset_options(options: Mapping[str, Any] | None, stacklevel: int = 3) -> dict[str, Any]:
    """The known `reset` options of `options`; unknown keys are ignored with a warning.

    This is the one policy of every face (ParallelEnv, AEC, centralized env, VecEnvs): not an
    error, because PettingZoo's API test passes arbitrary options and expects a reset. Its
    probe, exactly `PETTINGZOO_PROBE`, is ignored without a warning; any other unknown key a
    caller passes is reported.

    Raises:
        TypeError: when `options` is not a mapping (or None).
    """
    if options is None or options == PETTINGZOO_PROBE:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"reset options: got {type(options).__name__}; expected a dict such as "
                        "{'uav_positions': array (D, 2)} or None")
    unknown = sorted(str(key) for key in options if key not in RESET_OPTIONS)
    if unknown:
        warnings.warn(f"reset options: ignoring unknown {unknown}; known: {list(RESET_OPTIONS)}",
                      stacklevel=stacklevel)
    return {key: value for key, value in options.items() if key in RESET_OPTIONS}


def episode_metrics_from(info: Mapping[str, Any]) -> dict[str, float]:
    """The episode means in an info dict's flat keys, by their `EpisodeMetrics` names: the SB3
    faces' ``episode_metrics`` at the time limit."""
    return {name: float(info[key]) for name, key in EPISODE_INFO_KEYS.items()}


def check_seed(seed: Any) -> int | None:
    """Return `seed` as an int (or None), or raise TypeError/ValueError saying what is wrong."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed: got {type(seed).__name__} {seed!r}; expected a non-negative int or None")
    if seed < 0:
        raise ValueError(f"seed: got {seed}; expected a non-negative int or None")
    return int(seed)


class UAVParallelEnv(ParallelEnv, EzPickle):
    """PettingZoo ParallelEnv over a single `World` (see the module docstring for the table)."""

    metadata: ClassVar[dict[str, Any]] = {"name": "uav_marl_v0", "render_modes": ["human", "rgb_array"],
                                          "render_fps": 8, "is_parallelizable": True}

    def __init__(self, config: EnvConfig | Mapping[str, Any] | str | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        EzPickle.__init__(self, config, render_mode, **overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: got {render_mode!r}; allowed: None, "
                             + ", ".join(map(repr, self.metadata["render_modes"])))
        self.config = make_config(config, **overrides)
        self.render_mode = render_mode
        self.world = World(self.config, batch_size=1)
        self.possible_agents = [f"uav_{d}" for d in range(self.config.n_uavs)]
        self.agents: list[str] = []
        encoder = self.world.encoder
        observation_space = gymnasium.spaces.Box(encoder.low, encoder.high, dtype=np.float32)
        action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        # One space object per agent, built once (PettingZoo asks for cached spaces).
        self.observation_spaces = {a: observation_space for a in self.possible_agents}
        self.action_spaces = {a: action_space for a in self.possible_agents}
        layout = state_layout(self.config)
        self.state_space = gymnasium.spaces.Box(layout.low, layout.high, dtype=np.float32)
        """Bounds of `state()` (an attribute: `parallel_to_aec` copies it at construction)."""
        self.last_step: WorldStep | None = None
        self.terminal_infos: dict[str, dict[str, Any]] | None = None
        """The infos of the last finished episode's final step, kept across the next reset."""
        self.episode_metrics = EpisodeMetrics(self.config.metrics)
        """The running episode means; the infos carry them as `EPISODE_INFO_KEYS`."""
        self._renderer = None

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    def state(self) -> np.ndarray:
        """The global state (S,) float32 of the world now, inside `state_space` (see the module
        docstring and `uav_marl.core.state`).

        Raises:
            RuntimeError: before the first reset.
        """
        if self.last_step is None:
            raise RuntimeError("state() before reset(): call reset() first")
        return self.world.state(self.last_step)[0]

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode; returns (observations, infos) keyed by agent."""
        seed = check_seed(seed)
        options = reset_options(options)
        step = self.world.reset(seed=seed, uav_positions=options.get("uav_positions"))
        self.agents = self.possible_agents[:]
        self.last_step = step
        self.episode_metrics.reset()
        if self.render_mode == "human":
            self.render()
        return self._observations(step), self._infos(step)

    def stack_actions(self, actions: Any) -> np.ndarray:
        """Check an action dict against the live agents and stack it to (1, D, 2) float64 (finiteness
        is checked by `World.step`). Values must be real numbers: numeric strings and complex
        numbers are a TypeError naming the agent."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions: got {type(actions).__name__}; expected a dict agent -> action")
        if actions.keys() != set(self.agents):
            missing = [a for a in self.agents if a not in actions]
            unknown = [a for a in actions if a not in self.agents]
            parts = ([f"missing actions for {missing}"] if missing else []) + (
                [f"unknown agents {unknown}"] if unknown else [])
            raise KeyError(f"actions: {'; '.join(parts)}; expected exactly {self.agents}")
        try:  # the fast path: one conversion for all agents; World.step checks finiteness
            stacked = real_array([actions[a] for a in self.agents], "actions")
        except (TypeError, ValueError):
            stacked = None
        if stacked is None or stacked.shape != (len(self.agents), 2):
            self._raise_bad_action(actions)
        return stacked[None]

    def _raise_bad_action(self, actions: Mapping[str, Any], cause: Exception | None = None) -> NoReturn:
        """Name the first agent whose action is not numeric, not of shape (2,) or not finite."""
        for agent in self.agents:
            try:
                action = real_array(actions[agent], agent)
            except (TypeError, ValueError) as err:
                raise TypeError(f"{agent}: action {actions[agent]!r} is not numeric (real numbers only)") from err
            if action.shape != (2,):
                raise ValueError(f"{agent}: action has shape {action.shape}; expected (2,)")
            if not np.isfinite(action).all():
                raise ValueError(f"{agent}: action {action.tolist()} contains NaN or inf") from cause
        raise ValueError(f"actions: could not stack them to shape ({len(self.agents)}, 2)") from cause

    def step(self, actions: Mapping[str, Any]):
        """Apply one action per live agent; returns (obs, rewards, terminations, truncations, infos)."""
        if not self.agents:
            raise RuntimeError("step() called with no live agents: the episode has ended or reset() "
                               "was never called; call reset()")
        stacked = self.stack_actions(actions)
        try:
            step = self.world.step(stacked)
        except ValueError as err:  # the World refused the actions (and changed nothing): name the agent
            self._raise_bad_action(actions, err)
        self.last_step = step
        self.episode_metrics.add(step)
        agents = self.agents
        observations, infos = self._observations(step), self._infos(step)
        rewards = dict(zip(agents, step.reward[0].tolist(), strict=True))
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, step.truncated)
        if step.truncated:
            self.agents = []
            self.terminal_infos = infos
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _observations(self, step: WorldStep) -> dict[str, np.ndarray]:
        return {a: step.observation[0, d] for d, a in enumerate(self.possible_agents)}

    def _infos(self, step: WorldStep) -> dict[str, dict[str, Any]]:
        physics = step.physics(0)
        means = self.episode_metrics.means()
        physics.update((key, float(means[name][0]) if means else 0.0) for name, key in EPISODE_INFO_KEYS.items())
        # A dict per agent: wrappers (SuperSuit) write agent-specific keys into them.
        return {a: dict(physics) for a in self.possible_agents}

    def get_sim_state(self) -> dict[str, Any]:
        """Everything the next steps depend on (world and generators), for exact checkpoints.

        Pickling the env itself re-creates it from its arguments (EzPickle), which is what
        SuperSuit's copies need; this is the state a resumed run needs instead.
        """
        return {"world": self.world, "agents": list(self.agents), "last_step": self.last_step,
                "episode_metrics": self.episode_metrics}

    def set_sim_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `get_sim_state` returned."""
        self.world, self.agents = state["world"], list(state["agents"])
        self.last_step, self.episode_metrics = state["last_step"], state["episode_metrics"]

    def render(self) -> np.ndarray | None:
        """Top-down view: an RGB array in 'rgb_array' mode, a window in 'human' mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("You are calling render method without specifying any render mode.")
            return None
        if self.last_step is None:
            raise RuntimeError("render() before reset(): call reset() first")
        if self._renderer is None:
            from uav_marl.render import Renderer

            self._renderer = Renderer(self.config, self.world.tracks, self.possible_agents,
                                      human=self.render_mode == "human", fps=self.metadata["render_fps"])
        frame = self._renderer.draw(self.last_step, index=0)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def joint_spaces(observation_space: gymnasium.spaces.Box, n_agents: int) -> tuple[gymnasium.spaces.Box, ...]:
    """Observation and action spaces of one agent that controls `n_agents` UAVs (agent order)."""
    observation = gymnasium.spaces.Box(np.tile(observation_space.low, n_agents),
                                       np.tile(observation_space.high, n_agents), dtype=np.float32)
    return observation, gymnasium.spaces.Box(-1.0, 1.0, shape=(2 * n_agents,), dtype=np.float32)


def parallel_env(config: EnvConfig | Mapping[str, Any] | str | None = None, render_mode: str | None = None,
                 **overrides: Any) -> UAVParallelEnv:
    """The decentralized PettingZoo ParallelEnv (one agent per UAV-BS)."""
    return UAVParallelEnv(config, render_mode=render_mode, **overrides)


def env(config: EnvConfig | Mapping[str, Any] | str | None = None, render_mode: str | None = None,
        **overrides: Any):
    """The same environment through PettingZoo's AEC API (`parallel_to_aec`)."""
    return parallel_to_aec(parallel_env(config, render_mode=render_mode, **overrides))
