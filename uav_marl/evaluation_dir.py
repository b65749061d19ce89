"""The evaluation folder: its layout (`EvaluationDir`), writing it whole (`save_evaluation`), the
trajectories file and the summary table it holds.

`uav_marl.evaluation.run_evaluation` computes an evaluation and writes it here; the report reads
it. `EvaluationDir` records where each trained policy came from (its run and model checksum),
which the report checks.

Re-evaluating into a folder replaces the earlier evaluation whole: evaluation.json is written
last and records the checksum of every file of this evaluation, an earlier evaluation's files
that this one does not write (a sweep.csv before ``--no-sweep``) are removed, and nothing else
in the folder is touched. A reader refuses files that differ from the record (an interrupted
evaluation, or an edited or truncated file).
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uav_marl.config import ConfigError, atomic_path, atomic_write_text, sha256
from uav_marl.tables import markdown_table

__all__ = [
    "SUMMARY_METRICS",
    "EvaluationDir",
    "Trajectory",
    "check_writable_folder",
    "load_trajectories",
    "markdown_summary",
    "npz_problem",
    "save_evaluation",
    "save_trajectories",
    "sha256",
    "training_note",
    "training_notes",
    "write_frame",
]

SUMMARY_METRICS = ("reward", "r_fair", "sum_throughput_mbps", "rate_p5_mbps", "service_availability",
                   "hotspot_distance_m")
"""The metrics the summary reports with intervals."""


@dataclass(frozen=True)
class Trajectory:
    """One evaluation episode of one world, step by step (t = 0..T)."""

    uav_position: np.ndarray
    """(T + 1, D, 2)"""
    hotspot_centre: np.ndarray
    """(T + 1, D, 2)"""
    ue_position: np.ndarray
    """(T + 1, D, N, 2)"""
    wind: np.ndarray
    """(T + 1, 2), zero at t = 0"""
    drift: np.ndarray
    """(T + 1, D)"""
    actions: np.ndarray
    """(T, D, 2) the policy's outputs"""
    ue_sinr_db: np.ndarray
    """(T + 1, D, N)"""
    ue_rate_mbps: np.ndarray
    """(T + 1, D, N)"""
    aoa_spread: np.ndarray
    """(T + 1, D) from the observation"""
    r_fair: np.ndarray
    """(T + 1,)"""
    reward: np.ndarray
    """(T,) team reward (mean over agents)"""
    move: np.ndarray | None = None
    """(T + 1, D, 2) the commanded moves (m) the World recorded, zero at t = 0; None in files saved
    before it was kept"""


def check_writable_folder(path: str | os.PathLike, option: str = "--out") -> None:
    """Raise a one-line ConfigError unless a folder can be made (or written) at `path`: checked
    before any work by creating and removing a temporary folder where it would be written
    (permissions alone do not tell: root may write everywhere but /proc and /sys refuse it)."""
    path = Path(path)
    anchor = path
    while not os.path.lexists(anchor) and anchor != anchor.parent:
        anchor = anchor.parent
    if not anchor.is_dir():
        what = "a dangling symlink" if anchor.is_symlink() and not anchor.exists() else "a file"
        where = "" if anchor == path else f", so {path} cannot be made"
        raise ConfigError(f"{anchor}: is {what}{where}; choose another {option}")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".uav-marl-probe-", dir=anchor))
    except OSError as err:
        raise ConfigError(f"{path}: cannot be written ({err.strerror}); choose another {option} on a writable file "
                          "system") from None


def training_note(source: Any) -> str | None:
    """'latest checkpoint, episode 18 of 200' for a trained policy whose run had not finished
    (its `source`, as `evaluation.json` records it); None for a finished run's final model, a
    controller, or an older record that does not say."""
    if not isinstance(source, Mapping) or source.get("finished", True):
        return None
    return f"latest checkpoint, episode {source.get('episodes', '?')} of {source.get('planned_episodes', '?')}"


def training_notes(runs: Any) -> dict[str, str]:
    """{label: `training_note`} for the unfinished runs among an evaluation's recorded runs."""
    notes = {label: training_note(source) for label, source in runs.items()} if isinstance(runs, Mapping) else {}
    return {label: note for label, note in notes.items() if note is not None}


def markdown_summary(summary: pd.DataFrame, metrics: Sequence[str] = SUMMARY_METRICS,
                     notes: Mapping[str, str] | None = None) -> str:
    """A markdown table 'mean [low, high]' per group and metric; a policy with a note (an
    unfinished run's `training_note`) shows it beside its label."""
    notes = notes or {}
    keys = [c for c in ("policy", "wind", "scenario", "wind_speed") if c in summary]
    rows = [{**{k: str(row[k]) for k in keys}, "episodes": str(int(row["episodes"])),
             **{m: f"{row[m]:.3g} [{row[m + '_low']:.3g}, {row[m + '_high']:.3g}]" for m in metrics}}
            for _, row in summary.iterrows()]
    for row in rows:
        if "policy" in row and row["policy"] in notes:
            row["policy"] = f"{row['policy']} ({notes[row['policy']]})"
    return markdown_table(rows, [*keys, "episodes", *metrics], formatter=str)


def write_frame(frame: pd.DataFrame, path: str | os.PathLike) -> None:
    """Atomically write a DataFrame as CSV."""
    atomic_write_text(path, frame.to_csv(index=False))


@dataclass(frozen=True)
class EvaluationDir:
    """The layout of an evaluation folder, written by `run_evaluation` and read by the report.

    ::

        evaluation.json              what was evaluated: labels, their runs and model checksums,
                                     scenarios, winds, episodes, seed, env
        episodes.csv                 one row per (policy, wind, scenario, episode)
        summary.csv, summary.md      mean and interval per (policy, wind, scenario)
        summary_eval_scenarios.csv   the same over eval-a and eval-b together
        sweep.csv                    the wind-speed sweep (if run)
        trajectories.npz             one recorded episode per (scenario, policy)
    """

    path: Path

    def __init__(self, path: str | os.PathLike) -> None:
        object.__setattr__(self, "path", Path(path))

    def __fspath__(self) -> str:
        return str(self.path)

    @property
    def info_file(self) -> Path:
        return self.path / "evaluation.json"

    @property
    def episodes_csv(self) -> Path:
        return self.path / "episodes.csv"

    @property
    def summary_csv(self) -> Path:
        return self.path / "summary.csv"

    @property
    def summary_md(self) -> Path:
        return self.path / "summary.md"

    @property
    def summary_eval_csv(self) -> Path:
        return self.path / "summary_eval_scenarios.csv"

    @property
    def sweep_csv(self) -> Path:
        return self.path / "sweep.csv"

    @property
    def trajectories_file(self) -> Path:
        return self.path / "trajectories.npz"

    @property
    def outputs(self) -> tuple[Path, ...]:
        """Every file an evaluation writes here, evaluation.json last: the only files a new
        evaluation into this folder replaces or removes."""
        return (self.episodes_csv, self.summary_csv, self.summary_md, self.summary_eval_csv, self.sweep_csv,
                self.trajectories_file, self.info_file)

    def is_evaluation(self) -> bool:
        return self.info_file.is_file()

    def check(self) -> EvaluationDir:
        """This evaluation folder, or a one-line ConfigError saying what the path is instead."""
        if not self.path.exists():
            raise ConfigError(f"{self.path}: no such evaluation folder")
        if not self.path.is_dir():
            raise ConfigError(f"{self.path}: is a file, not an evaluation folder")
        if not self.is_evaluation():
            raise ConfigError(f"{self.path}: not an evaluation folder (no evaluation.json); write one with "
                              "uav-marl evaluate ... --out DIR")
        return self

    def check_new(self) -> None:
        """Raise unless an evaluation may be written here (new, empty, or an earlier evaluation;
        and writable: checked before any work, `check_writable_folder`)."""
        if self.path.exists() and not self.path.is_dir():
            raise ConfigError(f"{self.path}: is a file; choose a folder for the evaluation")
        if self.path.is_dir() and not self.is_evaluation() and any(self.path.iterdir()):
            raise ConfigError(f"{self.path}: exists and holds other files; choose a new or empty folder (an "
                              "earlier evaluation there would be replaced)")
        check_writable_folder(self.path)

    def info(self) -> dict[str, Any]:
        self.check()
        try:
            info = json.loads(self.info_file.read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(f"{self.info_file}: unreadable ({str(err).splitlines()[0]}); evaluate again") from err
        if not isinstance(info, dict):
            raise ConfigError(f"{self.info_file}: not written by uav-marl evaluate")
        if info.get("incomplete"):
            raise ConfigError(f"{self.path}: an evaluation was being written here when it stopped; evaluate again")
        self._verify(info.get("files"))
        return info

    def _verify(self, files: Any) -> None:
        """Check the files evaluation.json records (None: written before it recorded them)."""
        if files is None:
            return
        names = {path.name for path in self.outputs}
        if not isinstance(files, dict) or not all(name in names and isinstance(d, str) for name, d in files.items()):
            raise ConfigError(f"{self.info_file}: not written by uav-marl evaluate (unknown files recorded)")
        for name, digest in files.items():
            path = self.path / name
            if not path.is_file():
                raise ConfigError(f"{self.path}: {name} of this evaluation is missing; evaluate again")
            if sha256(path) != digest:
                raise ConfigError(f"{path}: differs from what the evaluation wrote (edited, truncated, or left by an "
                                  "interrupted evaluation); evaluate again")

    def written_before(self) -> set[str]:
        """The files an earlier evaluation here wrote (all an evaluation writes, where its
        evaluation.json does not record them): the only ones a new evaluation may remove."""
        names = {path.name for path in self.outputs} - {self.info_file.name}
        try:
            files = json.loads(self.info_file.read_text()).get("files")
        except (OSError, ValueError, AttributeError):
            return names if self.is_evaluation() else set()
        return names & set(files) if isinstance(files, (dict, list)) else names

    def _recorded(self) -> set[str] | None:
        """The names evaluation.json records (None: an evaluation written before it recorded them)."""
        files = self.info().get("files")
        return None if files is None else set(files)

    def _frame(self, path: Path) -> pd.DataFrame:
        try:
            return pd.read_csv(path)
        except FileNotFoundError as err:
            raise ConfigError(f"{self.path}: no {path.name}; evaluate again") from err

    def summary_eval_scenarios(self) -> pd.DataFrame:
        return self._frame(self.summary_eval_csv)

    def sweep(self) -> pd.DataFrame | None:
        """The wind sweep, or None when this evaluation ran none (a sweep.csv that it does not
        record is not this evaluation's)."""
        recorded = self._recorded()
        present = self.sweep_csv.exists() if recorded is None else self.sweep_csv.name in recorded
        return self._frame(self.sweep_csv) if present else None

    def trajectories(self) -> dict[str, dict[str, Trajectory]]:
        if not self.trajectories_file.is_file():
            raise ConfigError(f"{self.path}: no {self.trajectories_file.name}; evaluate again")
        return load_trajectories(self.trajectories_file)


def save_evaluation(out: str | os.PathLike, episodes: pd.DataFrame, summary: pd.DataFrame,
                    sweep: pd.DataFrame | None, info: Mapping[str, Any], overall: pd.DataFrame | None = None,
                    trajectories: Mapping[str, Mapping[str, Trajectory]] | None = None) -> Path:
    """Write episodes.csv, summary.csv, summary.md, sweep.csv, summary_eval_scenarios.csv,
    trajectories.npz (those given) and evaluation.json into `out`.

    An earlier evaluation there is replaced whole: first evaluation.json says an evaluation is
    being written (a reader refuses the folder until it is done), then the files are written,
    the earlier evaluation's files that this one does not write are removed (`written_before`),
    and evaluation.json is written last with the checksum of every file. Nothing else in the
    folder is touched.
    """
    folder = EvaluationDir(out)
    folder.check_new()
    written = [folder.episodes_csv, folder.summary_csv, folder.summary_md]
    written += [path for path, value in ((folder.sweep_csv, sweep), (folder.summary_eval_csv, overall),
                                         (folder.trajectories_file, trajectories)) if value is not None]
    previous = folder.written_before()
    folder.path.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder.info_file, json.dumps({"incomplete": True, "files": sorted(
        previous | {path.name for path in written})}) + "\n")
    write_frame(episodes, folder.episodes_csv)
    write_frame(summary, folder.summary_csv)
    atomic_write_text(folder.summary_md, markdown_summary(summary, notes=training_notes(info.get("runs"))) + "\n")
    if sweep is not None:
        write_frame(sweep, folder.sweep_csv)
    if overall is not None:
        write_frame(overall, folder.summary_eval_csv)
    if trajectories is not None:
        save_trajectories(folder.trajectories_file, trajectories)
    for name in sorted(previous - {path.name for path in written}):
        stale = folder.path / name
        if stale.is_symlink() or stale.is_file():
            stale.unlink()  # the earlier evaluation's, which this one did not write
    files = {path.name: sha256(path) for path in written}
    atomic_write_text(folder.info_file, json.dumps({**dict(info), "files": files}, indent=2, default=str) + "\n")
    return folder.path


def save_trajectories(path: str | os.PathLike, trajectories: Mapping[str, Mapping[str, Trajectory]]) -> None:
    """Save {scenario: {policy: Trajectory}} as one .npz (keys 'scenario/policy/field')."""
    arrays = {f"{scenario}/{policy}/{field.name}": getattr(t, field.name)
              for scenario, by_policy in trajectories.items() for policy, t in by_policy.items()
              for field in dataclasses.fields(Trajectory) if getattr(t, field.name) is not None}
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def load_trajectories(path: str | os.PathLike) -> dict[str, dict[str, Trajectory]]:
    """Inverse of `save_trajectories`. Nothing is unpickled: a file it did not write (random
    bytes, a pickle, object arrays, other entries) is a one-line ConfigError."""
    not_ours = f"{path}: not a trajectories file that uav-marl evaluate wrote"
    fields = {field.name for field in dataclasses.fields(Trajectory)}
    grouped: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ConfigError(f"{not_ours} (a single array, not an .npz); evaluate again")
        with data:
            for key in data.files:
                parts = key.split("/")
                if len(parts) != 3 or parts[2] not in fields:
                    raise ConfigError(f"{not_ours} (an entry {key!r}); evaluate again")
                grouped.setdefault(parts[0], {}).setdefault(parts[1], {})[parts[2]] = data[key]
        return {s: {p: Trajectory(**arrays) for p, arrays in by_policy.items()} for s, by_policy in grouped.items()}
    except ConfigError:
        raise
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile) as err:
        raise ConfigError(f"{not_ours} ({npz_problem(err)}); evaluate again") from None


def npz_problem(err: BaseException) -> str:
    """What a failed ``np.load(..., allow_pickle=False)`` of an .npz says about the file, in words
    that never suggest allowing pickles (numpy's own do)."""
    if isinstance(err, TypeError):
        return "some of its arrays are missing"
    if "Object arrays" in str(err):
        return "it holds object arrays; pickled data is never loaded"
    if "pickle" in str(err):  # numpy takes whatever is neither .npz nor .npy for a pickle
        return "not an .npz of plain arrays; pickled data is never loaded"
    return f"damaged: {' '.join(str(err).split()) or type(err).__name__}"
