"""Training and evaluation metrics: append-only CSV files plus TensorBoard scalars.

Rows are flushed as they are written; a resumed run first cuts each file back to the rows
its checkpoint had seen, so a crash never leaves duplicated or missing rows.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from uav_marl.core.episode import BASIC_METRICS, DETAILED_METRICS

TRAIN_COLUMNS = ("episode", "env_steps", "world", *BASIC_METRICS, "exploration_sigma", "wall_seconds")
EVAL_COLUMNS = ("episode", "env_steps", "scenario", "eval_episode", *DETAILED_METRICS, "wall_seconds")
FILES = {"train": ("train.csv", TRAIN_COLUMNS), "eval": ("eval.csv", EVAL_COLUMNS)}


def truncate_rows(path: Path, rows: int) -> None:
    """Keep the header and the first `rows` complete data rows of a CSV file."""
    with open(path, "rb") as handle:
        lines = handle.read().split(b"\n")
    kept = [line for line in lines[:rows + 1] if line]
    with open(path, "wb") as handle:
        handle.write(b"\n".join(kept) + b"\n")
        handle.flush()
        os.fsync(handle.fileno())


class MetricsLog:
    """The metrics files of a run directory (``metrics/train.csv`` and ``metrics/eval.csv``)."""

    def __init__(self, run_dir: Path, counts: dict[str, int] | None = None, tensorboard: bool = True) -> None:
        self.folder = run_dir / "metrics"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.counts = {kind: 0 for kind in FILES}
        self.handles, self.writers = {}, {}
        for kind, (name, columns) in FILES.items():
            path = self.folder / name
            if counts is not None and path.exists():
                truncate_rows(path, counts[kind])
                self.counts[kind] = counts[kind]
                handle = open(path, "a", newline="")  # noqa: SIM115 - kept open for the run
            else:
                handle = open(path, "w", newline="")  # noqa: SIM115
                csv.writer(handle).writerow(columns)
            self.handles[kind] = handle
            self.writers[kind] = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        self.tensorboard = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard = SummaryWriter(str(run_dir / "tb" / "metrics"))

    def add(self, kind: str, rows: Iterable[dict[str, Any]]) -> None:
        """Append rows to the `kind` file ('train' or 'eval') and mirror them to TensorBoard."""
        rows = list(rows)
        if not rows:
            return
        self.writers[kind].writerows(rows)
        self.handles[kind].flush()
        os.fsync(self.handles[kind].fileno())
        self.counts[kind] += len(rows)
        if self.tensorboard is not None:
            for row in rows:
                prefix = "train" if kind == "train" else f"eval/{row['scenario']}"
                for metric in (BASIC_METRICS if kind == "train" else DETAILED_METRICS):
                    self.tensorboard.add_scalar(f"{prefix}/{metric}", row[metric], row["episode"])
            self.tensorboard.flush()

    def close(self) -> None:
        for handle in self.handles.values():
            handle.close()
        if self.tensorboard is not None:
            self.tensorboard.close()
