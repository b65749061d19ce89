"""A TorchRL-native face: B worlds of the numpy core as one batched `EnvBase` (the `torchrl` extra).

``UAVTorchRLEnv(config, num_worlds=B)`` has ``batch_size=[B]`` and one agent group, ``"uav"``,
of D agents (TorchRL's multi-agent layout, as its PettingZoo wrapper builds it):

| key | shape | spec |
|---|---|---|
| ``("uav", "observation")`` | (B, D, obs_dim) float32 | bounds of the ParallelEnv's observation space |
| ``("uav", "action")`` | (B, D, 2) float32 | [-1, 1] (the ParallelEnv's action space) |
| ``("uav", "reward")`` | (B, D, 1) float32 | each agent's reward |
| ``("uav", "done" / "terminated" / "truncated")`` | (B, D, 1) bool | per world and agent |
| ``"done"`` / ``"terminated"`` / ``"truncated"`` | (B, 1) bool | per world |
| ``"state"`` | (B, 8 D + 3) float32 | the global state for centralized critics (`uav_marl.core.state`) |
| ``("uav", "info", "r_fair" / "sum_throughput_mbps")`` | (B, D) float32 | the world's R_fair and sum rate (Mbps) |
| ``("uav", "info", "fair_share")`` | (B, D) float32 | each UAV's share of R_fair |

With ``record_episodes=True`` each finished episode's means (reward, R_fair, sum throughput: the
columns of a run's train.csv) wait in `pop_episode_metrics` until read, one dict per world.
`get_sim_state` / `set_sim_state` keep everything the next steps depend on (the worlds with their
generators, the current step, the running episode means) for exact checkpoints: after
`set_sim_state` the next reset hands back the restored current step instead of drawing a new one,
so a collector's ``reset()`` resumes the episode the checkpoint was taken in.

Episodes end by truncation after ``episode.max_steps`` steps, never by termination; TorchRL's
rollouts and collectors then reset the worlds whose ``"_reset"`` is set (``step_and_maybe_reset``),
which is the whole batch, since all worlds start and end together (the worlds run in lockstep, so
a ``"_reset"`` of some of them is refused). The tensors live on `device` (the physics runs in
numpy on the CPU; actions are read back from the device).

Both seedings step one `World` of B worlds in one vectorized call; they differ in where its random
numbers come from (``seeding=``, `uav_marl.core.streams`). The seed is ``set_seed(seed)``'s (or
``seed=``'s), which the next reset uses; later resets continue the worlds' generators, as a
ParallelEnv reset without a seed does:

- ``"batch"`` (default): one generator per concern draws for all B worlds at once, seeded with
  ``seed``. The worlds are those of ``BatchedVecEnv(num_worlds=B)`` and of
  ``evaluation.run_episodes(episodes=B, seed=seed)``; with B = 1, the ParallelEnv's reset with
  ``seed``. World b's numbers depend on the other worlds, so it is not the ParallelEnv's episode
  for any seed.
- ``"per_world"``: each world has its own seed stream, world b's seeded with ``seed + b``: world b
  is exactly ``parallel_env(config).reset(seed=seed + b)`` followed by its resets without a seed.
  It costs B generator calls per draw instead of one (see BENCHMARKS.md for both rates).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_marl.config import EnvConfig, is_integer, make_config
from uav_marl.core import World, WorldStep
from uav_marl.core.episode import EpisodeMetrics
from uav_marl.core.observation import ObservationEncoder
from uav_marl.core.state import state_layout
from uav_marl.core.streams import SEEDINGS, Seeding
from uav_marl.env import check_seed

GROUP = "uav"
"""The agent group: all D UAV-BSs, agent d of the group being ``uav_d`` of the ParallelEnv."""
INFO_KEYS = ("r_fair", "sum_throughput_mbps", "fair_share")
"""The ``(GROUP, "info")`` entries, each (B, D) float32."""


class Snapshot(NamedTuple):
    """What one reset or step of all B worlds hands the env (numpy, B on the leading axis)."""

    observation: np.ndarray
    """(B, D, obs_dim) float32."""
    reward: np.ndarray
    """(B, D) per-agent reward."""
    state: np.ndarray
    """(B, S) float32 global state."""
    truncated: np.ndarray
    """(B,) bool: the world's episode has reached its length."""
    r_fair: np.ndarray
    """(B,) R_fair."""
    sum_throughput_mbps: np.ndarray
    """(B,) sum of UE rates."""
    fair_share: np.ndarray
    """(B, D) each UAV's share of R_fair."""


class Worlds:
    """One `World` of B worlds, seeded as `seeding` says (see the module docstring)."""

    def __init__(self, config: EnvConfig, num_worlds: int, seeding: Seeding, record_episodes: bool = False) -> None:
        self.world = World(config, batch_size=num_worlds, seeding=seeding)
        self.record_episodes = record_episodes
        self.episode_metrics = EpisodeMetrics(config.metrics)
        self.last_step: WorldStep | None = None
        self.restored = False
        """Whether the next reset hands back `last_step` (set by `set_state`) instead of drawing."""
        self.finished: list[dict[str, float]] = []

    def reset(self, worlds: np.ndarray | None, seed: int | None) -> Snapshot:
        """Reset every world (`worlds`, a (B,) bool mask, must select all of them or be None).

        Raises:
            ValueError: for a mask that leaves some worlds out.
        """
        if worlds is not None and not worlds.all():
            raise ValueError(f"_reset: got a reset of worlds {np.flatnonzero(worlds).tolist()} of "
                             f"{len(worlds)}; the worlds run in lockstep and reset together")
        if self.restored and seed is None:
            self.restored = False
            return self.snapshot(self.last_step)
        self.restored = False
        self.episode_metrics.reset()
        self.last_step = self.world.reset(seed=seed)
        return self.snapshot(self.last_step)

    def step(self, actions: np.ndarray) -> Snapshot:
        self.last_step = self.world.step(actions)
        if not self.record_episodes:
            return self.snapshot(self.last_step)
        self.episode_metrics.add(self.last_step)
        if self.last_step.truncated:
            means = self.episode_metrics.means()
            self.finished.extend({key: float(value[w]) for key, value in means.items()}
                                 for w in range(self.world.batch_size))
        return self.snapshot(self.last_step)

    def state(self) -> dict[str, Any]:
        """The worlds (with their generators), the current step and the running episode means."""
        return {"world": self.world, "last_step": self.last_step, "episode_metrics": self.episode_metrics}

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `state` returned; the next reset without a seed hands back its current step."""
        self.world, self.last_step, self.episode_metrics = state["world"], state["last_step"], state["episode_metrics"]
        self.restored = True

    def snapshot(self, step: WorldStep) -> Snapshot:
        return Snapshot(step.observation, step.reward, self.world.state(step),
                        np.full(self.world.batch_size, step.truncated), step.r_fair, step.sum_throughput_mbps,
                        step.fair_share)


class UAVTorchRLEnv(EnvBase):
    """TorchRL `EnvBase` over B worlds of the numpy core (see the module docstring).

    Args:
        config: an `EnvConfig`, a preset name, a mapping or None (as `uav_marl.config.make_config`).
        num_worlds: B, the batch size.
        seeding: ``"batch"`` (one generator per concern for all worlds) or ``"per_world"`` (world b
            with its own generators, seeded with seed + b).
        seed: if given, `set_seed(seed)` before the first reset.
        device: where the tensors live.
        record_episodes: keep each finished episode's means for `pop_episode_metrics`.
        **overrides: config overrides (``wind="gust"``, ``channel__model="uma_av"``, ...).

    Raises:
        ValueError: for an unknown `seeding` or a `num_worlds` that is not an integer >= 1.
    """

    def __init__(self, config: EnvConfig | Mapping[str, Any] | str | None = None, num_worlds: int = 1,
                 seeding: Seeding = "batch", seed: int | None = None, device: torch.device | str = "cpu",
                 record_episodes: bool = False, **overrides: Any) -> None:
        if seeding not in SEEDINGS:
            raise ValueError(f"seeding: got {seeding!r}; allowed: {', '.join(map(repr, SEEDINGS))}")
        if not is_integer(num_worlds) or num_worlds < 1:
            raise ValueError(f"num_worlds: got {num_worlds!r}; allowed: an integer >= 1")
        num_worlds = int(num_worlds)
        config = make_config(config, **overrides)
        worlds = Worlds(config, num_worlds, seeding, record_episodes)
        super().__init__(device=device, batch_size=torch.Size([num_worlds]))
        self.config = config
        self.worlds = worlds
        self.seeding = seeding
        self.num_worlds = num_worlds
        self.n_uavs = self.config.n_uavs
        self.agent_names = [f"uav_{d}" for d in range(self.n_uavs)]
        self.pending_seed: int | None = None
        """The seed the next reset uses (`set_seed`), then None."""
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """The agent groups (TorchRL's and BenchMARL's ``group_map``): ``{"uav": ["uav_0", ...]}``."""
        return {GROUP: list(self.agent_names)}

    def _make_specs(self) -> None:
        b, d, device = self.num_worlds, self.n_uavs, self.device
        encoder = ObservationEncoder(self.config)
        layout = state_layout(self.config)
        obs_dim = len(encoder.low)

        def box(low: np.ndarray, high: np.ndarray, shape: tuple[int, ...]) -> Bounded:
            low, high = (torch.as_tensor(bound, dtype=torch.float32).expand(shape).clone() for bound in (low, high))
            return Bounded(low=low, high=high, shape=shape, dtype=torch.float32, device=device)

        def flags(shape: tuple[int, ...]) -> Composite:
            return Composite({key: Categorical(n=2, shape=shape, dtype=torch.bool, device=device)
                              for key in ("done", "terminated", "truncated")}, shape=shape[:-1], device=device)

        info = Composite({key: Unbounded(shape=(b, d), dtype=torch.float32, device=device) for key in INFO_KEYS},
                         shape=(b, d), device=device)
        self.observation_spec = Composite({
            GROUP: Composite({"observation": box(encoder.low, encoder.high, (b, d, obs_dim)), "info": info},
                             shape=(b, d), device=device),
            "state": box(layout.low, layout.high, (b, layout.dim)),
        }, shape=(b,), device=device)
        self.action_spec = Composite({GROUP: Composite(
            {"action": box(np.float32(-1.0), np.float32(1.0), (b, d, 2))}, shape=(b, d), device=device)},
            shape=(b,), device=device)
        self.reward_spec = Composite({GROUP: Composite(
            {"reward": Unbounded(shape=(b, d, 1), dtype=torch.float32, device=device)}, shape=(b, d), device=device)},
            shape=(b,), device=device)
        done = flags((b, 1))
        done[GROUP] = flags((b, d, 1))
        self.done_spec = done

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32)).to(self.device)

    def _output(self, snapshot: Snapshot, reward: bool) -> TensorDict:
        b, d, device = self.num_worlds, self.n_uavs, self.device
        truncated = torch.from_numpy(snapshot.truncated).to(device).unsqueeze(-1)
        terminated = torch.zeros_like(truncated)
        per_world = {"r_fair": snapshot.r_fair, "sum_throughput_mbps": snapshot.sum_throughput_mbps}
        info = {key: self._tensor(value).unsqueeze(-1).expand(b, d).contiguous() for key, value in per_world.items()}
        info["fair_share"] = self._tensor(snapshot.fair_share)
        agent_truncated = truncated.unsqueeze(-1).expand(b, d, 1).contiguous()  # writable in place
        group = {"observation": self._tensor(snapshot.observation),
                 "info": TensorDict(info, batch_size=(b, d), device=device),
                 "done": agent_truncated, "terminated": torch.zeros_like(agent_truncated), "truncated": agent_truncated}
        if reward:
            group["reward"] = self._tensor(snapshot.reward).unsqueeze(-1)
        return TensorDict({GROUP: TensorDict(group, batch_size=(b, d), device=device),
                           "state": self._tensor(snapshot.state),
                           "done": truncated, "terminated": terminated, "truncated": truncated},
                          batch_size=self.batch_size, device=device)

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The (B,) worlds a ``"_reset"`` (per world or per agent) selects; None: all."""
        if tensordict is None:
            return None
        masks = [mask.reshape(self.num_worlds, -1).any(-1) for mask in
                 (tensordict.get("_reset", None), tensordict.get((GROUP, "_reset"), None)) if mask is not None]
        if not masks:
            return None
        return torch.stack(masks).any(0).cpu().numpy()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDict:
        seed, self.pending_seed = self.pending_seed, None
        return self._output(self.worlds.reset(self._reset_mask(tensordict), seed), reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDict:
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        return self._output(self.worlds.step(actions), reward=True)

    def _set_seed(self, seed: int | None) -> None:
        self.pending_seed = check_seed(seed)

    def pop_episode_metrics(self) -> list[dict[str, float]]:
        """The means of every episode finished since the last call, one dict per world (in world
        order, episode by episode): ``reward`` (the mean over agents), ``r_fair``, ``sum_throughput_mbps``."""
        finished, self.worlds.finished = self.worlds.finished, []
        return finished

    def get_sim_state(self) -> dict[str, Any]:
        """Everything the next steps depend on (worlds and generators, the current step, the episode
        means so far, a pending seed), for exact checkpoints (`uav_marl.train.state_codec`)."""
        return {**self.worlds.state(), "pending_seed": self.pending_seed}

    def set_sim_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `get_sim_state` returned (see the module docstring for the next reset)."""
        self.worlds.set_state(state)
        self.pending_seed = state["pending_seed"]
