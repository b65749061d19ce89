"""The run directory: the one module that knows its layout, and its single-writer lock.

::

    config.yaml            the resolved TrainConfig (env included)
    manifest.json          versions, seed, command, progress, checkpoints with checksums
    run.lock               an OS file lock held by the one process training here
    run.lock.json          who holds it (PID, host, start time, command)
    metrics/train.csv      one row per training episode
    metrics/eval.csv       one row per evaluation episode (eval-a, eval-b) at each evaluation point
    tb/                    TensorBoard logs (our metrics and SB3's losses)
    checkpoints/ckpt_*/    one folder per checkpoint (see `CheckpointDir`)
    final_model.zip        the trained model
    final_eval/            a study trial's cached final evaluation

Everything else (CLI, demo, report, bench, runner, studies) reaches these files through
`RunDir`, so a change of layout is a change here.

Guarantees kept here: one writer at a time (`RunDir.lock`, an exclusive OS lock through
`filelock`; the OS drops it when its holder dies, so a crashed run never blocks the next one);
files are written with the permissions the umask gives (`uav_marl.config.atomic_write_text`
creates its temporary file as any writer would); readers raise one-line `RunDirError`s that
name the directory and the fix.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import filelock
import pandas as pd

from uav_marl.config import ConfigError, atomic_write_text
from uav_marl.train.config import TrainConfig, load_train_config, save_train_config

logger = logging.getLogger(__name__)


class RunDirError(ConfigError):
    """An expected problem with a run directory (missing, not a run, locked, edited, ...)."""


class NotARunError(RunDirError):
    """The path does not hold a run directory."""


class RunLockedError(RunDirError):
    """Another process holds the run directory's lock."""


class CheckpointError(RunDirError, RuntimeError):
    """A checkpoint is missing, truncated, corrupted or not loadable without running code."""


class LegacyCheckpointError(CheckpointError):
    """A checkpoint of an older uav-marl whose state is a pickle: refused, as loading it would
    run code from the file. The run must be trained again (from the same seed it is the same run)."""


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write a run-directory file (with the permissions the umask gives)."""
    atomic_write_text(path, text)


@dataclass(frozen=True)
class CheckpointDir:
    """The files of one checkpoint folder.

    ::

        model.zip          the SB3 model (weights, optimizers, counters); loaded without unpickling
        replay_buffer.npz  the replay buffer (TD3)
        state.json         trainer state, config, random states, simulators (plain JSON ...)
        state.npz          ... whose arrays live here (loaded with allow_pickle=False)
        train.csv          a copy of metrics/train.csv as it was at this checkpoint
        eval.csv           a copy of metrics/eval.csv as it was at this checkpoint
    """

    path: Path

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def model_file(self) -> Path:
        return self.path / "model.zip"

    @property
    def replay_buffer_file(self) -> Path:
        return self.path / "replay_buffer.npz"

    @property
    def state_file(self) -> Path:
        return self.path / "state.json"

    @property
    def arrays_file(self) -> Path:
        return self.path / "state.npz"

    def metrics_copy(self, kind: str) -> Path:
        """The checkpoint's copy of metrics/<kind>.csv."""
        return self.path / f"{kind}.csv"

    def staging(self) -> CheckpointDir:
        """Where this checkpoint is written before it is renamed into place."""
        return CheckpointDir(self.path.with_name(f".{self.name}.tmp"))

    def aside(self) -> CheckpointDir:
        """Where an older checkpoint of the same name waits while this one replaces it."""
        return CheckpointDir(self.path.with_name(f".{self.name}.old"))


@dataclass(frozen=True)
class LockHolder:
    """Who holds a run directory's lock."""

    pid: int | None
    host: str
    started: str
    command: str

    def describe(self) -> str:
        if self.pid is None:
            return "another process (it has not recorded itself yet)"
        return f"process {self.pid} on {self.host}, started {self.started}"


@dataclass(frozen=True)
class RunDir:
    """Typed paths, small readers and the writer lock of one run directory."""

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
    def lock_file(self) -> Path:
        return self.path / "run.lock"

    @property
    def lock_info_file(self) -> Path:
        return self.path / "run.lock.json"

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
    def tb_metrics_dir(self) -> Path:
        """TensorBoard logs of our metrics."""
        return self.tb_dir / "metrics"

    @property
    def tb_sb3_dir(self) -> Path:
        """TensorBoard logs of SB3 (losses)."""
        return self.tb_dir / "sb3"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    def checkpoint_dir(self, name: str) -> Path:
        return self.checkpoints_dir / name

    def checkpoint(self, name: str) -> CheckpointDir:
        """The files of checkpoint `name`."""
        return CheckpointDir(self.checkpoint_dir(name))

    @staticmethod
    def checkpoint_name(episodes: int) -> str:
        """The name of the checkpoint taken after `episodes` training episodes."""
        return f"ckpt_{episodes:09d}"

    @property
    def final_model(self) -> Path:
        return self.path / "final_model.zip"

    @property
    def final_model_partial(self) -> Path:
        """Where the final model is written before it is renamed into place."""
        return self.path / ".final_model.tmp.zip"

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

    def check_run(self) -> RunDir:
        """This run directory, or a one-line NotARunError saying what the path is instead."""
        if not self.path.exists():
            raise NotARunError(f"{self.path}: no such run directory")
        if not self.path.is_dir():
            raise NotARunError(f"{self.path}: is a file, not a run directory")
        if not self.is_run():
            hint = ("training started here but never reached its first checkpoint; train it again"
                    if self.exists() else "train one with: uav-marl train --run-dir DIR")
            raise NotARunError(f"{self.path}: not a run directory (no manifest.json); {hint}")
        return self

    def check_new(self) -> None:
        """Raise unless a fresh run may start here: the path is new, an empty directory, or a
        run that never reached its first checkpoint (it starts over; nothing is lost)."""
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"{self.path}: is a file; choose a directory with --run-dir")
        if self.is_run():
            raise FileExistsError(f"{self.path} already holds a run; resume it with --resume "
                                  f"{self.path} or choose another --run-dir")
        if self.path.is_dir() and not self.exists():
            ours = {self.lock_file.name, self.lock_info_file.name}
            others = sorted(p.name for p in self.path.iterdir() if p.name not in ours)
            if others:
                shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
                raise RunDirError(f"{self.path}: exists and holds other files ({shown}), not a run; "
                                  "choose a new or empty --run-dir")

    def manifest(self) -> dict[str, Any]:
        """The manifest (a one-line error naming the directory if it is missing or unreadable)."""
        self.check_run()
        try:
            data = json.loads(self.manifest_file.read_text())
        except OSError as err:
            raise CheckpointError(f"{self.manifest_file}: cannot be read ({err.strerror})") from err
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise CheckpointError(f"{self.manifest_file}: unreadable manifest (not valid JSON: {err})") from err
        if not isinstance(data, dict) or not isinstance(data.get("checkpoints", []), list):
            raise CheckpointError(f"{self.manifest_file}: not a uav-marl manifest")
        return data

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        """Atomically write the manifest."""
        write_text(self.manifest_file, json.dumps(manifest, indent=2, sort_keys=True) + "\n")

    def finished(self) -> bool:
        return self.is_run() and bool(self.manifest().get("finished"))

    def config(self) -> TrainConfig:
        """The run's TrainConfig (one-line errors for a missing or unreadable config.yaml)."""
        if not self.path.is_dir():
            self.check_run()
        if not self.config_file.is_file():
            raise NotARunError(f"{self.path}: not a run directory (no config.yaml)")
        try:
            return load_train_config(self.config_file)
        except ConfigError as err:
            if str(err).startswith(str(self.config_file)):
                raise
            raise RunDirError(f"{self.config_file}: {err}") from err

    def write_config(self, config: TrainConfig) -> None:
        """Atomically write config.yaml."""
        self.path.mkdir(parents=True, exist_ok=True)
        save_train_config(config, self.config_file)

    def train_metrics(self) -> pd.DataFrame:
        return self._metrics("train")

    def eval_metrics(self) -> pd.DataFrame:
        return self._metrics("eval")

    def _metrics(self, kind: str) -> pd.DataFrame:
        path = self.metrics_csv(kind)
        try:
            return pd.read_csv(path)
        except FileNotFoundError as err:
            raise RunDirError(f"{self.path}: no metrics/{kind}.csv; resume the run to restore it") from err
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
            raise RunDirError(f"{path}: unreadable ({str(err).splitlines()[0]}); resume the run to restore it") \
                from err

    def metrics_rows(self, kind: str) -> int:
        """Complete data rows in metrics/<kind>.csv (0 before the first)."""
        return count_rows(self.metrics_csv(kind))

    def train_rows(self) -> int:
        """Data rows in metrics/train.csv (0 before the first)."""
        return self.metrics_rows("train")

    # --- checkpoints and models -------------------------------------------------------------------

    def latest_valid_checkpoint(self, manifest: dict[str, Any] | None = None,
                                report: bool = True) -> dict[str, Any]:
        """The newest checkpoint entry whose files all match their checksums.

        Skipped checkpoints are reported on stderr; none valid is a CheckpointError listing why.
        """
        manifest = self.manifest() if manifest is None else manifest
        problems = []
        for entry in reversed(manifest.get("checkpoints", [])):
            try:
                verify_files(self.checkpoint(entry["name"]).path, entry["files"])
            except CheckpointError as err:
                problems.append(str(err))
                continue
            if report:
                for problem in problems:
                    logger.warning(f"skipped {problem}")
            return entry
        raise CheckpointError(f"{self.path}: no valid checkpoint to resume from"
                              + (": " + "; ".join(problems) if problems else " (none was written)"))

    def model_file(self) -> tuple[Path, str]:
        """The model a user of this run gets (final model, else the latest valid checkpoint's),
        verified against the manifest; returns (path, sha256)."""
        manifest = self.manifest()
        final = manifest.get("final_model")
        if manifest.get("finished") and final:
            path = self.path / final["file"]
            if not path.is_file() or sha256(path) != final["sha256"]:
                raise CheckpointError(f"{path}: missing or corrupted (checksum differs from the manifest)")
            return path, final["sha256"]
        entry = self.latest_valid_checkpoint(manifest)
        checkpoint = self.checkpoint(entry["name"])
        return checkpoint.model_file, entry["files"][checkpoint.model_file.name]

    # --- the writer lock --------------------------------------------------------------------------

    def lock_holder(self) -> LockHolder:
        """What the current holder recorded about itself (best effort)."""
        try:
            data = json.loads(self.lock_info_file.read_text())
            return LockHolder(int(data["pid"]), str(data["host"]), str(data["started"]), str(data.get("command", "")))
        except (OSError, ValueError, KeyError, TypeError):
            return LockHolder(None, "?", "?", "")

    @contextlib.contextmanager
    def lock(self, command: str = "") -> Iterator[None]:
        """Hold the run directory's exclusive lock for the block, or raise RunLockedError at once.

        The lock is an OS file lock (flock through `filelock`): the OS releases it when the
        holder exits or dies, so a lock left by a killed process never blocks.
        """
        self.path.mkdir(parents=True, exist_ok=True)
        lock = filelock.FileLock(self.lock_file, timeout=0, thread_local=False)
        try:
            lock.acquire()
        except filelock.Timeout:
            raise RunLockedError(f"{self.path} is in use by {self.lock_holder().describe()}; wait for it to "
                                 "finish or stop it (only one process may train in a run directory)") from None
        try:
            started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
            write_text(self.lock_info_file, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                                        "started": started, "command": command}) + "\n")
            yield
        finally:
            with contextlib.suppress(OSError):
                self.lock_info_file.unlink()
            lock.release()


def count_rows(path: str | os.PathLike) -> int:
    """Complete data rows of a CSV file with a header (0 if it does not exist)."""
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except FileNotFoundError:
        return 0
    return max(0, data.count(b"\n") - 1)


def verify_files(folder: Path, checksums: dict[str, str]) -> None:
    """Raise CheckpointError unless every file exists with its recorded checksum."""
    for name, expected in checksums.items():
        path = folder / name
        if not path.is_file():
            raise CheckpointError(f"checkpoint {folder.name}: {name} is missing")
        actual = sha256(path)
        if actual != expected:
            raise CheckpointError(f"checkpoint {folder.name}: {name} is corrupted or truncated "
                                  f"(sha256 {actual[:12]}..., manifest says {expected[:12]}...)")
