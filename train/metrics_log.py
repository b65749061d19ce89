"""Training and evaluation metrics: append-only CSV files plus TensorBoard scalars.

Rows are flushed as they are written. Every checkpoint keeps a copy of both files as they
were; a resumed run first puts each file back to that copy, so a crash, a truncated or a
deleted file never leaves duplicated or missing rows (rows written after the checkpoint are
written again, identically, by the resumed run).
"""

from __future__ import annotations

import csv
import logging
import os
import shutil
from collections.abc import Iterable
from typing import Any

from torch.utils.tensorboard import SummaryWriter

from uav_marl.core.episode import BASIC_METRICS, DETAILED_METRICS
from uav_marl.train.rundir import CheckpointDir, RunDir, count_rows

logger = logging.getLogger(__name__)

TRAIN_COLUMNS = ("episode", "env_steps", "world", *BASIC_METRICS, "exploration_sigma", "wall_seconds")
EVAL_COLUMNS = ("episode", "env_steps", "scenario", "eval_episode", *DETAILED_METRICS, "wall_seconds")
COLUMNS = {"train": TRAIN_COLUMNS, "eval": EVAL_COLUMNS}


def restore_rows(run: RunDir, kind: str, checkpoint: CheckpointDir) -> str | None:
    """Put metrics/<kind>.csv back to the checkpoint's copy; returns a note if rows had been lost
    or altered (None if the file only had rows beyond the checkpoint, or none)."""
    path, copy = run.metrics_csv(kind), checkpoint.metrics_copy(kind)
    expected = copy.read_bytes()
    try:
        current = path.read_bytes()
    except FileNotFoundError:
        current = None
    if current is not None and current.startswith(expected):
        if len(current) > len(expected):
            with open(path, "r+b") as handle:
                handle.truncate(len(expected))
                os.fsync(handle.fileno())
        return None
    tmp = path.with_name(f".{path.name}.restore")
    shutil.copyfile(copy, tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    rows = count_rows(copy)
    if current is None:
        return f"metrics/{kind}.csv was missing; restored its {rows} rows from checkpoint {checkpoint.name}"
    held = max(0, current.count(b"\n") - 1)
    if expected.startswith(current):
        return f"metrics/{kind}.csv had lost rows ({held} of {rows}); restored them from checkpoint {checkpoint.name}"
    return (f"metrics/{kind}.csv held rows that differ from the {rows} of checkpoint {checkpoint.name}; "
            "restored the checkpoint's")


class MetricsLog:
    """The metrics files of a run directory (``metrics/train.csv`` and ``metrics/eval.csv``).

    Args:
        run: the run directory.
        checkpoint: on resume, the checkpoint whose copies the files are reconciled with
            (None: start both files afresh).
        tensorboard: also write TensorBoard scalars.
    """

    def __init__(self, run: RunDir, checkpoint: CheckpointDir | None = None, tensorboard: bool = True) -> None:
        run.metrics_dir.mkdir(parents=True, exist_ok=True)
        self.counts = {kind: 0 for kind in COLUMNS}
        self.handles, self.writers = {}, {}
        for kind, columns in COLUMNS.items():
            path = run.metrics_csv(kind)
            if checkpoint is not None:
                note = restore_rows(run, kind, checkpoint)
                if note is not None:
                    logger.warning(note)
                self.counts[kind] = count_rows(path)
                handle = open(path, "a", newline="")  # noqa: SIM115 - kept open for the run
            else:
                handle = open(path, "w", newline="")  # noqa: SIM115
                csv.writer(handle).writerow(columns)
                handle.flush()
            self.handles[kind] = handle
            self.writers[kind] = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        self.tensorboard = SummaryWriter(str(run.tb_metrics_dir)) if tensorboard else None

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
