"""What the `Trainer` drives: a `Learner`, one per training framework, and SB3's (`SB3Learner`).

The trainer owns the run: its directory, lock, manifest, metrics files, chunks of whole episodes,
evaluations, checkpoint cadence, stop rule, Ctrl-C and the final model's atomic write. A learner
owns the framework: its environments and model, one chunk of training, the policy the evaluations
roll out, and what a checkpoint holds for it. An algorithm builds its learner
(`uav_marl.train.algorithms.Algorithm.learner`); SB3's algorithms build an `SB3Learner`, BenchMARL's a
`uav_marl.train.benchmarl_learner.BenchMARLLearner`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure as configure_sb3_logger
from tqdm import tqdm

from uav_marl.env import episode_metrics_from
from uav_marl.policy import Policy
from uav_marl.train.algorithms import build_model, learn_cadence
from uav_marl.train.checkpoint import load_checkpoint, save_checkpoint
from uav_marl.train.config import TrainConfig
from uav_marl.train.envs import make_vec_env
from uav_marl.train.policy import TrainedPolicy
from uav_marl.train.rundir import CheckpointDir, RunDir

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv


class Learner(Protocol):
    """A framework's side of a training run (see the module docstring).

    Attributes:
        chunk_steps: vector steps of one `learn` call: whole episodes and whole training cycles.
        n_envs: the framework's environments per vector step (SB3's; BenchMARL's worlds).
    """

    chunk_steps: int
    n_envs: int

    @property
    def env_steps(self) -> int:
        """Environment transitions trained on so far (every world and, shared, every agent)."""

    def learn(self, bar: tqdm | None) -> list[dict[str, Any]]:
        """Train one chunk; returns a train.csv row per finished episode (the bar counts its steps)."""

    def policy(self) -> Policy:
        """The deterministic policy of the model now, for the trainer's evaluations."""

    def checkpoint(self, target: CheckpointDir, trainer_state: dict[str, Any], run: RunDir) -> dict[str, str]:
        """Write a checkpoint into `target` atomically; returns {file name: sha256}."""

    def save(self, path: Path) -> None:
        """Write the final model to `path` (the trainer renames it into place)."""

    def manifest_entries(self) -> dict[str, Any]:
        """What the run's manifest records about this learner (e.g. the realised update cadence)."""

    def close(self) -> None:
        """Release the framework's environments and files (the run is over or was interrupted)."""


class EpisodeRecorder(BaseCallback):
    """Collects a row per finished training episode (one per world) and drives the progress bar."""

    def __init__(self, agents_per_world: int, episode_offset: int, bar: tqdm | None) -> None:
        super().__init__()
        self.agents_per_world = agents_per_world
        self.episodes = episode_offset
        self.bar = bar
        self.rows: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        sigma = getattr(self.model, "exploration_sigma", math.nan)
        for index in range(0, len(infos), self.agents_per_world):
            metrics = infos[index].get("episode_metrics")
            if metrics is None and "terminal_observation" in infos[index]:  # a gymnasium face's flat keys
                metrics = episode_metrics_from(infos[index])
            if metrics is not None:
                self.episodes += 1
                self.rows.append({"episode": self.episodes, "env_steps": self.num_timesteps,
                                  "world": index // self.agents_per_world, "exploration_sigma": sigma, **metrics})
        if self.bar is not None:
            self.bar.update(len(infos))
        return True

    def pop_rows(self) -> list[dict[str, Any]]:
        rows, self.rows = self.rows, []
        return rows


class SB3Learner:
    """A stable-baselines3 model on the run's VecEnv (`make_vec_env`), built fresh or loaded from a
    checkpoint (`uav_marl.train.checkpoint`), with its TensorBoard log in the run's ``tb/sb3``.

    Args:
        config: the run's config.
        run: the run directory.
        episodes: training episodes done (0 fresh; the checkpoint's on resume).
        checkpoint: the checkpoint to load (None: a fresh model).
        state: that checkpoint's state (`read_checkpoint_state`).
    """

    def __init__(self, config: TrainConfig, run: RunDir, episodes: int = 0, checkpoint: CheckpointDir | None = None,
                 state: dict[str, Any] | None = None) -> None:
        self.config = config
        self.venv: VecEnv = make_vec_env(config)
        if checkpoint is None:
            self.model: BaseAlgorithm = build_model(config, self.venv)
        else:
            self.model = load_checkpoint(checkpoint, state, config, self.venv)
        self.model.set_logger(configure_sb3_logger(str(run.tb_sb3_dir), ["tensorboard"]))
        self.n_envs = self.venv.num_envs
        self.chunk_steps = learn_cadence(config, self.n_envs)
        self.recorder = EpisodeRecorder(config.agents_per_world, episodes, None)

    @property
    def env_steps(self) -> int:
        return int(self.model.num_timesteps)

    def learn(self, bar: tqdm | None) -> list[dict[str, Any]]:
        # One SB3 learn() call per chunk; SB3's progress fraction restarts with every call, which is
        # harmless while learning rates and clip ranges are constants, as here.
        self.recorder.bar = bar
        self.model.learn(self.chunk_steps * self.n_envs, reset_num_timesteps=False, callback=self.recorder,
                         progress_bar=False)
        return self.recorder.pop_rows()

    def policy(self) -> Policy:
        return TrainedPolicy(self.model, self.config.run.mode, self.config.run.algo)

    def checkpoint(self, target: CheckpointDir, trainer_state: dict[str, Any], run: RunDir) -> dict[str, str]:
        return save_checkpoint(target, self.model, self.venv, trainer_state, self.config, run)

    def save(self, path: Path) -> None:
        self.model.save(path)

    def manifest_entries(self) -> dict[str, Any]:
        return self.config.algorithm.manifest_entries(self.config, self.n_envs)

    def close(self) -> None:
        self.venv.close()
