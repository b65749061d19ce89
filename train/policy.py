"""Trained SB3 models behind the common `Policy` interface, for centralized and shared modes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from uav_marl.core import World, WorldStep
from uav_marl.train.checkpoint import load_run


class TrainedPolicy:
    """A trained model acting deterministically on the observations of B worlds.

    Centralized models see each world's concatenated observation and output 2 D numbers;
    shared models see each UAV's observation and output its 2 numbers.
    """

    def __init__(self, model: BaseAlgorithm, mode: str, name: str, source: dict[str, str] | None = None) -> None:
        self.model, self.mode, self.name = model, mode, name
        self.source = source
        """Where the model came from (`load_run`'s: its run, file, checksum and training
        episodes; None: built in memory).
        Evaluations record it, so that a report can check what it is given."""

    def reset(self, world: World) -> None:
        pass

    def act(self, step: WorldStep) -> np.ndarray:
        obs = step.observation
        batch, n_uavs, _ = obs.shape
        flat = obs.reshape(batch, -1) if self.mode == "centralized" else obs.reshape(batch * n_uavs, -1)
        actions, _ = self.model.predict(flat, deterministic=True)
        return np.asarray(actions, dtype=np.float64).reshape(batch, n_uavs, 2)


def load_policy(run_dir: str | Path, name: str | None = None) -> TrainedPolicy:
    """The final model of a run (or its latest valid checkpoint if it did not finish), verified
    against the manifest's checksums and loaded without unpickling anything."""
    model, config, source = load_run(run_dir)
    return TrainedPolicy(model, config.run.mode, name or f"{config.run.algo}-{config.run.mode}", source)
