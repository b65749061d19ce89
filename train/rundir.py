"""The run directory: the one module that knows its layout, and its single-writer lock.

::

    config.yaml            the resolved TrainConfig (env included)
    manifest.json          versions, seed, command, progress, checkpoints with checksums
    run.lock               an OS file lock held by the one process training here
    run.lock.json          who holds it (PID, host, start time, command)
    stop.request           present while someone asks the holder to checkpoint and stop
    metrics/train.csv      one row per training episode
    metrics/eval.csv       one row per evaluation episode (eval-a, eval-b) at each evaluation point
    tb/                    TensorBoard logs (our metrics and SB3's losses)
    checkpoints/ckpt_*/    one folder per checkpoint (see `CheckpointDir`)
    final_model.zip        the trained model
    final_policy.zip       in an archive, in its place: the parameters it acts with (the manifest's
                           final_model names it, with the trained model's checksum as trained_sha256)
    final_eval/            a study trial's cached final evaluation

Everything else (CLI, demo, report, bench, runner, studies) reaches these files through
`RunDir`, so a change of layout is a change here.

Guarantees kept here: one writer at a time (`RunDir.lock`, an exclusive OS lock through
`filelock`; the OS drops it when its holder dies, so a crashed run never blocks the next one);
files are written with the permissions the umask gives (`uav_marl.config.atomic_write_text`
creates its temporary file as any writer would); readers raise one-line `RunDirError`s that
name the directory and the fix.

Nothing outside the run directory is deleted: a checkpoint name is ``ckpt_`` and digits, a folder
directly under ``checkpoints/`` (`check_checkpoint_name`; a manifest naming anything else, such as
``../../x`` or an absolute path, is refused when it is read), `RunDir.remove_checkpoint` unlinks a
symlink rather than following it, and the writer who takes the lock removes what a writer killed
mid-checkpoint left in ``checkpoints/`` (`RunDir.tidy_checkpoints`), only names of the project's
own. Readers of a run that is training get a consistent model (`RunDir.read_model`).
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import os
import re
import shutil
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import filelock
import pandas as pd
import psutil

from uav_marl.config import ConfigError, atomic_write_text, sha256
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


CHECKPOINT_NAME = re.compile(r"ckpt_[0-9]{9,}")
"""The names `RunDir.checkpoint_name` gives: the only checkpoint names a manifest may hold."""
CHECKPOINT_LEFTOVER = re.compile(r"\.(ckpt_[0-9]{9,})\.(tmp|old)")
"""`CheckpointDir.staging` and `CheckpointDir.aside` names: what a checkpoint write killed midway leaves."""
FILE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
"""A plain file name (no separator, not '.' or '..', not hidden): the files a manifest may list."""
MODEL_READ_ATTEMPTS = 5
"""How often `RunDir.read_model` chooses again when the training run moved on while it read."""


def check_checkpoint_name(name: Any) -> str:
    """`name` if it is a checkpoint name uav-marl writes (``ckpt_`` and digits: a folder directly
    under checkpoints/), else a CheckpointError: a path of any other shape must never be opened
    or deleted."""
    if not isinstance(name, str) or not CHECKPOINT_NAME.fullmatch(name):
        raise CheckpointError(f"checkpoint name {name!r} is not one uav-marl writes (ckpt_ and the episode count, "
                              "a folder directly under checkpoints/)")
    return name


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write a run-directory file (with the permissions the umask gives)."""
    atomic_write_text(path, text)


@dataclass(frozen=True)
class CheckpointDir:
    """The files of one checkpoint folder.

    ::

        model.zip          the SB3 model (weights, optimizers, counters); loaded without unpickling
        replay_buffer.npz  the replay buffer (off-policy algorithms: `Algorithm.off_policy`)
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
class ModelCopy:
    """A run's model read whole into memory (`RunDir.read_model`): its bytes match `sha256`."""

    path: Path
    """Where it was read from (final_model.zip or a checkpoint's model.zip)."""
    data: bytes
    sha256: str
    episodes: int
    """Training episodes behind the model (the run's, or its checkpoint's)."""
    finished: bool
    """Whether it is the final model of a finished run (else the latest valid checkpoint's)."""
    trained_sha256: str = ""
    """The checksum of the model it is (`RunDir.trained_model_sha256`: an archive's acting policy
    names the model it was cut from; any other file is that model itself)."""

    def __post_init__(self) -> None:
        if not self.trained_sha256:
            object.__setattr__(self, "trained_sha256", self.sha256)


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
        """checkpoints/<name>; a CheckpointError unless `name` is a checkpoint name uav-marl writes."""
        return self.checkpoints_dir / check_checkpoint_name(name)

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
    def final_policy(self) -> Path:
        """An archive's acting policy of the final model (`uav_marl.train.acting_policy`), in its place."""
        return self.path / "final_policy.zip"

    def trained_model_sha256(self, manifest: dict[str, Any] | None = None) -> str:
        """The checksum of the final model the run trained: the one its final evaluation and its
        archive copies are keyed by (an archive's acting policy records it as ``trained_sha256``)."""
        final = (self.manifest() if manifest is None else manifest)["final_model"]
        return final.get("trained_sha256", final["sha256"])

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

    @staticmethod
    def containing(path: str | os.PathLike) -> RunDir | None:
        """The run directory `path` is or lies in (None: none): the nearest folder at or above it
        with config.yaml and either manifest.json or run.lock (a run before its first checkpoint)."""
        resolved = Path(path).resolve()
        for folder in (resolved, *resolved.parents):
            run = RunDir(folder)
            if run.exists() and (run.is_run() or run.lock_file.exists()):
                return run
        return None

    def check_new(self) -> None:
        """Raise unless a fresh run may start here: the path is new, an empty directory, or a
        run that never reached its first checkpoint (it starts over; nothing is lost)."""
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"{self.path}: is a file; choose a directory with --run-dir")
        if self.is_run():
            raise FileExistsError(f"{self.path} already holds a run; resume it with --resume "
                                  f"{self.path} or choose another --run-dir")
        if self.path.is_dir() and not self.exists():
            ours = {self.lock_file.name, self.lock_info_file.name, self.stop_request_file.name}
            others = sorted(p.name for p in self.path.iterdir() if p.name not in ours)
            if others:
                shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
                raise RunDirError(f"{self.path}: exists and holds other files ({shown}), not a run; "
                                  "choose a new or empty --run-dir")

    def manifest(self) -> dict[str, Any]:
        """The manifest (a one-line error naming the directory if it is missing or unreadable)."""
        return self._parse_manifest(self._manifest_bytes())

    def checkpoint_episodes(self) -> int:
        """Training episodes at the run's last checkpoint (0 before its first, or not a run yet)."""
        return int(self.manifest().get("progress", {}).get("episodes", 0)) if self.is_run() else 0

    def _manifest_bytes(self) -> bytes:
        self.check_run()
        try:
            return self.manifest_file.read_bytes()
        except OSError as err:
            raise CheckpointError(f"{self.manifest_file}: cannot be read ({err.strerror})") from err

    def _parse_manifest(self, raw: bytes) -> dict[str, Any]:
        try:
            data = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise CheckpointError(f"{self.manifest_file}: unreadable manifest (not valid JSON: {err})") from err
        if not isinstance(data, dict) or not isinstance(data.get("checkpoints", []), list):
            raise CheckpointError(f"{self.manifest_file}: not a uav-marl manifest")
        self._check_manifest_names(data)
        return data

    def _check_manifest_names(self, data: dict[str, Any]) -> None:
        """Refuse a manifest naming any path but its own checkpoint folders and plain file names:
        pruning deletes the folders it names, so ``../../x`` or ``/x`` must never get that far."""
        edited = "the manifest was edited; restore it, or train the run again"
        for entry in data.get("checkpoints", []):
            if not isinstance(entry, dict) or not isinstance(entry.get("files"), dict):
                raise CheckpointError(f"{self.manifest_file}: not a uav-marl manifest (a checkpoint entry without "
                                      "its files)")
            try:
                check_checkpoint_name(entry.get("name"))
            except CheckpointError as err:
                raise CheckpointError(f"{self.manifest_file}: {err}; {edited}") from None
            for file, digest in entry["files"].items():
                if not FILE_NAME.fullmatch(file) or not isinstance(digest, str):
                    raise CheckpointError(f"{self.manifest_file}: checkpoint {entry['name']} lists {file!r}, not a "
                                          f"plain file name of the checkpoint; {edited}")
        final = data.get("final_model")
        if final is not None and (not isinstance(final, dict) or not isinstance(final.get("file"), str)
                                  or not FILE_NAME.fullmatch(final["file"])
                                  or not isinstance(final.get("sha256"), str)
                                  or not isinstance(final.get("trained_sha256", ""), str)):
            raise CheckpointError(f"{self.manifest_file}: final_model {final!r} is not a plain file of the run "
                                  f"with its checksum; {edited}")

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

    def model_file(self, manifest: dict[str, Any] | None = None) -> tuple[Path, str]:
        """The model a user of this run gets (final model, else the latest valid checkpoint's),
        verified against the manifest; returns (path, sha256)."""
        manifest = self.manifest() if manifest is None else manifest
        final = manifest.get("final_model")
        if manifest.get("finished") and final:
            path = self.path / final["file"]
            if not path.is_file() or sha256(path) != final["sha256"]:
                raise CheckpointError(f"{path}: missing or corrupted (checksum differs from the manifest)")
            return path, final["sha256"]
        entry = self.latest_valid_checkpoint(manifest)
        checkpoint = self.checkpoint(entry["name"])
        return checkpoint.model_file, entry["files"][checkpoint.model_file.name]

    def _model_episodes(self, manifest: dict[str, Any], path: Path) -> int | None:
        """The training episodes behind the model `model_file` chose from `manifest` (None: the
        final model of a finished run, whose episodes are the run's progress)."""
        final = manifest.get("final_model")
        if manifest.get("finished") and final and path == self.path / final["file"]:
            return None
        entry = next(e for e in manifest.get("checkpoints", []) if e["name"] == path.parent.name)
        episodes = entry.get("episodes")
        return episodes if isinstance(episodes, int) else int(entry["name"].removeprefix("ckpt_"))

    def read_model(self) -> ModelCopy:
        """The model a user of this run gets (as `model_file`), read whole into memory and
        checked against the manifest: a consistent copy even while the run trains.

        A reader cannot take the lock a training run holds throughout; it relies on the
        trainer's order instead: a checkpoint is complete and renamed into place before the
        manifest names it, and pruned only after the manifest stopped naming it. So when the
        chosen model is gone (pruned) or holds other bytes (re-saved) by the time it is read,
        the manifest has changed, and the model is chosen again from the new one. When the
        manifest did not change, the run itself is damaged: that CheckpointError is raised.
        """
        for _ in range(MODEL_READ_ATTEMPTS):
            raw = self._manifest_bytes()
            try:
                manifest = self._parse_manifest(raw)
                path, digest = self.model_file(manifest)
                data = path.read_bytes()
            except FileNotFoundError as err:
                problem = CheckpointError(f"{err.filename}: missing")
            except CheckpointError as err:
                problem = err
            else:
                if hashlib.sha256(data).hexdigest() == digest:
                    episodes = self._model_episodes(manifest, path)
                    if episodes is None:
                        return ModelCopy(path, data, digest, int(manifest.get("progress", {}).get("episodes", 0)),
                                         finished=True, trained_sha256=self.trained_model_sha256(manifest))
                    return ModelCopy(path, data, digest, episodes, finished=False)
                problem = CheckpointError(f"{path}: corrupted (checksum differs from the manifest)")
            if self._manifest_bytes() == raw:
                raise problem  # the manifest stood still while the model was chosen and read: the run is damaged
        raise CheckpointError(f"{self.path}: the run moved on {MODEL_READ_ATTEMPTS} times while its model was being "
                              "read; try again")

    def remove_checkpoint(self, name: str) -> None:
        """Delete checkpoints/<name> (a checkpoint name uav-marl writes): a folder is removed
        with its files, a symlink there is unlinked and never followed."""
        _remove(self.checkpoint_dir(name))

    def tidy_checkpoints(self) -> list[str]:
        """Remove what a writer killed mid-checkpoint left in checkpoints/; returns the names.

        Only the lock holder calls this (`lock` does), so no writer is active. Only the project's
        own names are touched, and only inside checkpoints/ (nothing when it is a symlink, or
        when the manifest is missing or unreadable): ``ckpt_*`` folders the manifest does not
        name (renamed into place just before a kill, or pruned halfway), ``.ckpt_*.tmp``
        (a checkpoint being written). ``.ckpt_*.old`` (the previous checkpoint of a name being
        re-saved) is put back when it is the copy the manifest records, else removed.
        """
        folder = self.checkpoints_dir
        if folder.is_symlink() or not folder.is_dir() or not self.is_run():
            return []
        try:
            entries = {entry["name"]: entry for entry in self.manifest().get("checkpoints", [])}
        except RunDirError:
            return []  # never delete on a manifest that cannot be trusted; the resume says what is wrong
        removed = []
        for path in sorted(folder.iterdir()):
            leftover = CHECKPOINT_LEFTOVER.fullmatch(path.name)
            try:
                if CHECKPOINT_NAME.fullmatch(path.name):
                    if path.name in entries:
                        continue
                elif leftover is not None and leftover.group(2) == "old" and leftover.group(1) in entries:
                    entry = entries[leftover.group(1)]
                    target = self.checkpoint_dir(entry["name"])
                    if not _verifies(target, entry["files"]) and _verifies(path, entry["files"]) \
                            and not path.is_symlink():
                        _remove(target)
                        os.replace(path, target)
                        logger.warning(f"{self.path}: checkpoint {target.name} was being re-saved when its writer "
                                       f"stopped; put back the copy the manifest records")
                        continue
                elif leftover is None:
                    continue  # not a name of ours: left alone
                _remove(path)
                removed.append(path.name)
            except OSError as err:
                logger.warning(f"{path}: left by an interrupted checkpoint write; could not remove it ({err})")
        if removed:
            logger.warning(f"{self.path}: removed what an interrupted checkpoint write left in checkpoints/: "
                           f"{', '.join(removed)}")
        return removed

    # --- the writer lock --------------------------------------------------------------------------

    @property
    def stop_request_file(self) -> Path:
        return self.path / "stop.request"

    def request_stop(self, reason: str) -> None:
        """Ask the process training here to finish its chunk, checkpoint and stop (`Trainer` looks
        at every chunk boundary); the way to stop a run that no signal reaches, such as a study's
        trial in a Ray worker's thread."""
        write_text(self.stop_request_file, reason + "\n")

    def stop_requested(self) -> bool:
        return self.stop_request_file.is_file()

    def clear_stop_request(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.stop_request_file.unlink()

    def empty_keeping_stop_request(self) -> None:
        """Remove everything in the run directory but a stop request (one a study driver may be
        writing now): for a run that starts over. A symlink in it is unlinked, never followed."""
        for entry in self.path.iterdir():
            if entry.name == self.stop_request_file.name:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()

    def holder_alive(self) -> bool | None:
        """Whether a process holds the lock now, by its record: False if none is recorded or the
        recorded process is gone (a killed holder leaves its record), None if it ran on another host
        (its PID cannot be checked from here). A process started after the record is another one
        that was given the same PID."""
        if not self.lock_info_file.exists():
            return False
        holder = self.lock_holder()
        if holder.pid is None:
            return False
        if holder.host != socket.gethostname():
            return None
        try:
            started = datetime.datetime.fromisoformat(holder.started).timestamp()
            return psutil.Process(holder.pid).create_time() <= started + 1.0
        except (psutil.Error, ValueError):
            return False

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
        holder exits or dies, so a lock left by a killed process never blocks. Whoever takes it
        first clears what a killed writer left half-written in checkpoints/ (`tidy_checkpoints`).

        A directory that cannot be created or written (under /proc or /sys, say), or a run.lock
        that is not a plain file (a directory, a symlink, dangling or not), is a one-line
        RunDirError; nothing there is removed or followed.
        """
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RunDirError(f"{self.path}: cannot be created ({err.strerror}); choose a --run-dir on a writable "
                              "file system") from None
        if self.lock_file.is_symlink() or (os.path.lexists(self.lock_file) and not self.lock_file.is_file()):
            kind = "a symlink" if self.lock_file.is_symlink() else "a directory" if self.lock_file.is_dir() else \
                "not a plain file"
            raise RunDirError(f"{self.lock_file}: is {kind}, not the run's lock file (uav-marl writes a plain file "
                              "there); remove it, then train again")
        lock = filelock.FileLock(self.lock_file, timeout=0, thread_local=False)
        try:
            lock.acquire()
        except filelock.Timeout:
            raise RunLockedError(f"{self.path} is in use by {self.lock_holder().describe()}; wait for it to "
                                 "finish or stop it (only one process may train in a run directory)") from None
        except OSError as err:
            raise RunDirError(f"{self.lock_file}: cannot be opened as the run's lock file ({err.strerror}); choose a "
                              "--run-dir on a writable file system") from None
        try:
            started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
            write_text(self.lock_info_file, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                                        "started": started, "command": command}) + "\n")
            self.tidy_checkpoints()  # the previous writer is gone: clear what it left half-written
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


def _verifies(folder: Path, checksums: dict[str, str]) -> bool:
    try:
        verify_files(folder, checksums)
    except CheckpointError:
        return False
    return True


def _remove(path: Path) -> None:
    """Remove a file, a folder with its contents, or a symlink (unlinked, never followed)."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)
