"""The run directory: the one module that knows its layout.

::

    config.yaml            the resolved TrainConfig (env included)
    manifest.json          versions, seed, command, progress, checkpoints with checksums
    metrics/train.csv      one row per training episode
    metrics/eval.csv       one row per evaluation episode (eval-a, eval-b) at each evaluation point
    tb/                    TensorBoard logs (our metrics and SB3's losses)
    checkpoints/ckpt_*/    one folder per checkpoint
    final_model.zip        the trained model
    final_eval/            a study trial's cached final evaluation

Everything else (CLI, demo, report, bench, runner, studies) reaches these files through
`RunDir`, so a change of layout is a change here.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from uav_marl.config import ConfigError
from uav_marl.train.config import TrainConfig, load_train_config


@dataclass(frozen=True)
class RunDir:
    """Typed paths (and small readers) of one run directory."""

    path: Path

    def __init__(self, path: str | os.PathLike) -> None:
        object.__setattr__(self, "path", Path(path))

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    @property
    def name(self) -> str:
        return self.path.name

    # --- paths ----------------------------------------------------------------------------------

    @property
    def config_file(self) -> Path:
        return self.path / "config.yaml"

    @property
    def manifest_file(self) -> Path:
        return self.path / "manifest.json"

    @property
    def metrics_dir(self) -> Path:
        return self.path / "metrics"

    @property
    def train_csv(self) -> Path:
        return self.metrics_dir / "train.csv"

    @property
    def eval_csv(self) -> Path:
        return self.metrics_dir / "eval.csv"

    def metrics_csv(self, kind: str) -> Path:
        """metrics/<kind>.csv for kind 'train' or 'eval'."""
        return self.metrics_dir / f"{kind}.csv"

    @property
    def tb_dir(self) -> Path:
        return self.path / "tb"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    def checkpoint_dir(self, name: str) -> Path:
        return self.checkpoints_dir / name

    @property
    def final_model(self) -> Path:
        return self.path / "final_model.zip"

    @property
    def final_eval_dir(self) -> Path:
        return self.path / "final_eval"

    # --- state ----------------------------------------------------------------------------------

    def exists(self) -> bool:
        """True once training has started here (config.yaml written)."""
        return self.config_file.is_file()

    def is_run(self) -> bool:
        """True if a manifest is present (the run wrote its first checkpoint or finished)."""
        return self.manifest_file.is_file()

    def manifest(self) -> dict[str, Any]:
        """The manifest (an error naming the directory if it is missing or unreadable)."""
        try:
            return json.loads(self.manifest_file.read_text())
        except FileNotFoundError as err:
            raise ConfigError(f"{self.path}: no manifest.json; is this a run directory?") from err
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ConfigError(f"{self.manifest_file}: not valid JSON ({err})") from err

    def finished(self) -> bool:
        return self.is_run() and bool(self.manifest().get("finished"))

    def config(self) -> TrainConfig:
        """The run's TrainConfig."""
        return load_train_config(self.config_file)

    def train_metrics(self) -> pd.DataFrame:
        return pd.read_csv(self.train_csv)

    def eval_metrics(self) -> pd.DataFrame:
        return pd.read_csv(self.eval_csv)

    def train_rows(self) -> int:
        """Data rows in metrics/train.csv (0 before the first)."""
        if not self.train_csv.exists():
            return 0
        with open(self.train_csv, "rb") as handle:
            return max(0, sum(1 for _ in handle) - 1)
