"""Evaluation: roll policies out on the paper's scenarios, summarise with bootstrap intervals,
and sweep the mean wind speed.

Episodes of one (policy, wind, scenario) run in lockstep as one batch of worlds seeded by the
evaluation seed, so every policy meets exactly the same episodes.

An evaluation cannot mislabel: every policy has one label (a mapping key; no '/' in it), a
scenario, wind or speed given twice is an error, and `EvaluationDir` records where each
trained policy came from (its run and model checksum), which the report checks.

Re-evaluating into a folder replaces the earlier evaluation whole: evaluation.json is written
last and records the checksum of every file of this evaluation, an earlier evaluation's files
that this one does not write (a sweep.csv before ``--no-sweep``) are removed, and nothing else
in the folder is touched. A reader refuses files that differ from the record (an interrupted
evaluation, or an edited or truncated file).
"""

from __future__ import annotations

import dataclasses
import hashlib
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
import scipy.stats
from tqdm import tqdm

from uav_marl.config import (
    EVAL_SCENARIOS,
    SCENARIOS,
    WIND_PRESETS,
    ConfigError,
    EnvConfig,
    atomic_path,
    atomic_write_text,
    config_to_dict,
    is_integer,
    make_config,
    scenario_config,
)
from uav_marl.core import World, team_reward
from uav_marl.core.episode import DETAILED_METRICS, EpisodeMetrics
from uav_marl.policy import Policy
from uav_marl.tables import markdown_table

EVAL_SEED = 20_240_601
"""Seed of the evaluation episodes: fixed, so that every policy meets the same episodes."""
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


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """`value` if it is an integer >= `minimum`, else a one-line ConfigError naming `name`."""
    if not is_integer(value) or value < minimum:
        raise ConfigError(f"{name}: got {value!r}; allowed: an integer >= {minimum}")
    return int(value)


def check_distinct(name: str, values: Sequence[Any], allowed: Sequence[Any] | None = None) -> tuple[Any, ...]:
    """`values` as a tuple if none repeats (and all are `allowed`), else a one-line ConfigError."""
    values = tuple(values)
    if not values:
        raise ConfigError(f"{name}: got none; give at least one")
    for value in values:
        if allowed is not None and value not in allowed:
            raise ConfigError(f"{name}: got {value!r}; allowed: {', '.join(map(str, allowed))}")
    repeated = sorted({str(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ConfigError(f"{name}: {', '.join(repeated)} given more than once; list each once")
    return values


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


def check_labels(labels: Sequence[str]) -> None:
    """Policy labels: non-empty strings without '/' (they key the trajectory file)."""
    for label in labels:
        if not isinstance(label, str) or not label.strip() or "/" in label or label != label.strip():
            raise ConfigError(f"policy label {label!r}: allowed: a non-empty name without '/' or surrounding spaces")


def run_episodes(policy: Policy, config: EnvConfig, scenario: str, episodes: int = 1, seed: int = EVAL_SEED,
                 record: bool = False) -> tuple[list[dict[str, Any]], list[Trajectory]]:
    """Run `episodes` episodes of `scenario` with `policy` (one batch of worlds, in lockstep).

    Returns:
        one dict per episode with the episode means of every reported metric, and, when
        `record`, one `Trajectory` per episode.
    """
    cfg = scenario_config(config, scenario)
    world = World(cfg, batch_size=check_count("episodes", episodes))
    step = world.reset(seed=seed)
    policy.reset(world)
    metrics = EpisodeMetrics(cfg.metrics, detailed=True, station_radius=cfg.hotspots.radius)
    steps, actions = [step], []
    while not step.truncated:
        action = policy.act(step)
        step = world.step(action)
        metrics.add(step)
        if record:
            steps.append(step)
            actions.append(action)
    means = metrics.means()
    rows = [{"scenario": scenario, "episode": k, **{name: float(v[k]) for name, v in means.items()}}
            for k in range(episodes)]
    trajectories = [_trajectory(steps, actions, k, world.encoder.spread_index) for k in range(episodes)] \
        if record else []
    return rows, trajectories


def _trajectory(steps: list, actions: list, k: int, spread_index: int) -> Trajectory:
    def stack(name: str) -> np.ndarray:
        return np.stack([getattr(s, name)[k] for s in steps])

    return Trajectory(
        uav_position=stack("uav_position"), hotspot_centre=stack("hotspot_centre"), ue_position=stack("ue_position"),
        wind=stack("wind"), drift=stack("drift"), actions=np.stack([a[k] for a in actions]),
        ue_sinr_db=stack("ue_sinr_db"), ue_rate_mbps=stack("ue_rate_mbps"),
        aoa_spread=np.stack([s.observation[k, :, spread_index] for s in steps]),
        r_fair=stack("r_fair"), reward=np.stack([team_reward(s.reward[k]) for s in steps[1:]]),
        move=stack("move"),
    )


def evaluate(policies: Mapping[str, Policy], config: EnvConfig, scenarios: Sequence[str] = ("eval-a", "eval-b"),
             winds: Sequence[str] = ("paper",), episodes: int = 5, seed: int = EVAL_SEED) -> pd.DataFrame:
    """Per-episode metrics of every policy on every (wind preset, scenario)."""
    check_labels(list(policies))
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    winds = check_distinct("winds", winds, list(WIND_PRESETS))
    check_count("episodes", episodes)
    rows = []
    for wind in winds:
        cfg = make_config(config, wind=wind)
        for name, policy in policies.items():
            for scenario in scenarios:
                episode_rows, _ = run_episodes(policy, cfg, scenario, episodes, seed)
                rows += [{"policy": name, "wind": wind, **row} for row in episode_rows]
    return pd.DataFrame(rows)


def bootstrap_interval(values: np.ndarray, confidence: float = 0.95, resamples: int = 2000,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of `values` (scipy.stats.bootstrap).

    A single value, or values that are all equal, give the degenerate interval (v, v).
    """
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2 or np.all(values == values[0]):
        return float(values.mean()), float(values.mean())
    result = scipy.stats.bootstrap((values,), np.mean, confidence_level=confidence, n_resamples=resamples,
                                   method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def summarize(episodes: pd.DataFrame, metrics: Sequence[str] = SUMMARY_METRICS,
              by: Sequence[str] = ("policy", "wind", "scenario")) -> pd.DataFrame:
    """Mean and 95% bootstrap interval of each metric per group."""
    rows = []
    for keys, group in episodes.groupby(list(by), sort=False):
        row: dict[str, Any] = dict(zip(by, keys, strict=True))
        row["episodes"] = len(group)
        for metric in metrics:
            low, high = bootstrap_interval(group[metric].to_numpy())
            row[metric], row[f"{metric}_low"], row[f"{metric}_high"] = float(group[metric].mean()), low, high
        rows.append(row)
    return pd.DataFrame(rows)


SWEEP_SPEEDS = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
"""Mean wind speeds (m/s) of the wind-speed sweep: `evaluate --sweep`, the demo and a study's final evaluation."""
SWEEP_APART = ("static",)
"""Policies the wind-resilience figures keep off the shared axis: static never moves and sits about 50
below the rest, which on one axis flattens every other policy onto the zero line."""


def wind_sweep(policies: Mapping[str, Policy], config: EnvConfig,
               speeds: Sequence[float] = SWEEP_SPEEDS,
               scenarios: Sequence[str] = ("eval-a", "eval-b"), episodes: int = 3,
               seed: int = EVAL_SEED) -> pd.DataFrame:
    """R_fair (and the other metrics) against the mean wind speed (``wind.constant_speed``) under
    the 'paper' wind preset: its components on (``WIND_PRESETS["paper"]``: constant, shear, gust and
    turbulence), any other registered component off."""
    check_labels(list(policies))
    speeds = check_distinct("sweep speeds", [float(s) for s in speeds])
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    check_count("sweep episodes", episodes)
    rows = []
    for speed in speeds:
        cfg = make_config(config, wind="paper", wind__constant_speed=float(speed))
        for name, policy in policies.items():
            for scenario in scenarios:
                episode_rows, _ = run_episodes(policy, cfg, scenario, episodes, seed)
                rows += [{"policy": name, "wind_speed": float(speed), **row} for row in episode_rows]
    return pd.DataFrame(rows)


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


def check_compatible(configs: Sequence[EnvConfig]) -> None:
    """Raise unless policies trained on `configs` observe and act in the same way (same
    observation layout, hotspots, and UAVs, whose section holds the action mapping and r_max)."""
    for other in configs[1:]:
        for field in ("observation", "hotspots", "uavs"):
            if getattr(other, field) != getattr(configs[0], field):
                raise ConfigError(f"the runs disagree on env.{field}; evaluate them separately")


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


def run_evaluation(policies: Mapping[str, Policy], config: EnvConfig, algorithms: Mapping[str, str],
                   out: str | os.PathLike, scenarios: Sequence[str] = ("eval-a", "eval-b", "random"),
                   winds: Sequence[str] = ("paper",), episodes: int = 10, seed: int | None = None,
                   sweep_speeds: Sequence[float] = (), sweep_episodes: int = 3,
                   targets: Sequence[str] = (), progress: bool = True) -> Path:
    """Evaluate, summarise, sweep and record trajectories; write everything into `out`.

    Policies are keyed by their labels; a policy with a ``source`` (a trained policy loaded from
    a run) is recorded with it in evaluation.json, so a report can check which runs it covers.
    """
    check_labels(list(policies))
    scenarios = check_distinct("scenarios", scenarios, SCENARIOS)
    winds = check_distinct("winds", winds, list(WIND_PRESETS))
    check_count("episodes", episodes)
    if sweep_speeds:
        check_distinct("sweep speeds", [float(s) for s in sweep_speeds])
        check_count("sweep episodes", sweep_episodes)
    if seed is not None:
        check_count("seed", seed, minimum=0)
    folder = EvaluationDir(out)
    folder.check_new()
    seed = EVAL_SEED if seed is None else seed
    units = len(policies) * (1 + bool(sweep_speeds))
    with tqdm(total=units, desc="evaluate", unit="policy", disable=not progress) as bar:
        frames, sweeps, trajectories = [], [], {s: {} for s in EVAL_SCENARIOS}
        for name, policy in policies.items():
            frames.append(evaluate({name: policy}, config, scenarios, winds, episodes, seed))
            for scenario in EVAL_SCENARIOS:
                _, recorded = run_episodes(policy, config, scenario, 1, seed, record=True)
                trajectories[scenario][name] = recorded[0]
            bar.update()
            if sweep_speeds:
                sweeps.append(wind_sweep({name: policy}, config, sweep_speeds, EVAL_SCENARIOS,
                                         sweep_episodes, seed))
                bar.update()
    episodes_frame = pd.concat(frames, ignore_index=True)
    summary = summarize(episodes_frame)
    overall = summarize(episodes_frame[episodes_frame["scenario"].isin(EVAL_SCENARIOS)],
                        by=("policy", "wind"))
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else None
    runs = {label: dict(policy.source) for label, policy in policies.items() if getattr(policy, "source", None)}
    return save_evaluation(folder.path, episodes_frame, summary, sweep, {
        "targets": list(targets) or list(policies), "labels": list(policies), "runs": runs,
        "algorithms": dict(algorithms), "scenarios": list(scenarios),
        "winds": list(winds), "episodes": episodes, "seed": seed, "sweep_speeds": list(sweep_speeds),
        "sweep_episodes": sweep_episodes, "env": config_to_dict(config)}, overall, trajectories)


__all__ = [
    "DETAILED_METRICS",
    "EVAL_SEED",
    "SUMMARY_METRICS",
    "EvaluationDir",
    "Trajectory",
    "bootstrap_interval",
    "check_compatible",
    "check_count",
    "check_distinct",
    "check_labels",
    "check_writable_folder",
    "evaluate",
    "load_trajectories",
    "markdown_summary",
    "npz_problem",
    "run_episodes",
    "run_evaluation",
    "save_evaluation",
    "save_trajectories",
    "summarize",
    "training_note",
    "training_notes",
    "wind_sweep",
    "write_frame",
]
