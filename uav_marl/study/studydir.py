"""The study directory: the one module that knows its layout, its driver lock and engine.json.

::

    study.yaml               the validated spec
    study.lock               an OS file lock held by the one driver (`study run`, `study resume`)
    engine.json              what the engine resolved and ran (`EngineRecord`)
    trials/<arm>/seed_<k>/   the trials' run directories (`RunDir`), each with
        final_eval/          its cached final evaluation (`FinalEvalDir`)
    trials/<arm>/.seed_<k>.copying/   a trial being copied in by ``--reuse`` (renamed into place)
    tune/<experiment>/       Tune's logs of each driver (local storage; never read back)
    report/                  written by `uav-marl study report`
    ARCHIVE.md               only in an archive (`uav_marl.study.archive`): finished trials without
                             checkpoints and the curves of those still training, which no driver
                             trains into

The engine, the final evaluation, the report, the demo and the benchmarks reach these files
through `StudyDir` (and a trial's own files through `RunDir`), so a change of layout is a change
here. The layout is that of every earlier version: a study started by older code resumes and
reports (`EngineRecord.from_dict` brings its engine.json up to date when it is read).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from uav_marl.config import ConfigError, atomic_write_text, write_mapping
from uav_marl.study.spec import StudySpec, Trial, read_spec_file, spec_from_dict, trial_key
from uav_marl.train.config import train_config_from_dict, train_config_to_dict, training_digest
from uav_marl.train.rundir import RunDir

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FinalEvalDir:
    """The files of a trial's cached final evaluation (``final_eval/`` of its run directory).

    ::

        episodes.csv   K episodes per evaluation scenario on the fixed evaluation seed
        sweep.csv      the wind-speed sweep
        info.json      K, the model's checksum and the run's budget; written last, so a
                       final_eval/ with an info.json is complete
    """

    path: Path

    @classmethod
    def of(cls, run: RunDir) -> FinalEvalDir:
        return cls(run.final_eval_dir)

    @property
    def episodes_file(self) -> Path:
        return self.path / "episodes.csv"

    @property
    def sweep_file(self) -> Path:
        return self.path / "sweep.csv"

    @property
    def info_file(self) -> Path:
        return self.path / "info.json"

    def complete(self) -> bool:
        """True once the final evaluation is complete (info.json is written last)."""
        return self.info_file.is_file()

    def info(self) -> dict[str, Any]:
        return json.loads(self.info_file.read_text())


def trial_done(run: RunDir) -> bool:
    """A trial that needs nothing more: trained to its end and evaluated (what `--reuse` copies, an
    archive keeps and a report times)."""
    return run.is_run() and run.finished() and FinalEvalDir.of(run).complete()


@dataclass(frozen=True)
class EngineRecord:
    """engine.json: what the engine resolved when the study started and what its drivers ran."""

    storage: str | None = None
    """Tune's storage given at the start (a cluster's shared path or bucket); None: ``tune/`` here."""
    address: str | None = None
    """The Ray cluster given at the start; None: a private local Ray per driver."""
    reused: Mapping[str, str] = field(default_factory=dict)
    """{trial key: source run directory} of the trials ``--reuse`` copied in; where the source's study
    had itself copied the trial in, ", copied there from <its origin>" follows (`copy_provenance`)."""
    experiments: tuple[str, ...] = ()
    """The names of the Tune experiments the drivers ran, in order."""
    drivers: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """{experiment: {"max_concurrent": trials at once, "cpus_per_trial": CPUs each, "machine": the
    driver's CPU and core count}}; empty for a study started before engine.json kept it."""
    trial_configs: Mapping[str, Mapping[str, Any]] | None = None
    """{trial key: its resolved TrainConfig as a mapping}; None for a study started before they were kept."""

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EngineRecord:
        """engine.json's content, with a study from before drivers named their own experiments
        brought up to date: its Tune state is never read, and a storage that was the study's own
        folder (written as an absolute path, which in a copied study names the original) becomes
        local."""
        storage = data.get("storage")
        if "experiment" in data and data["experiment"] and storage and "://" not in storage \
                and (Path(storage) / StudyDir.SPEC).exists():
            storage = None
        return cls(storage=storage, address=data.get("address"), reused=dict(data.get("reused") or {}),
                   experiments=tuple(data.get("experiments") or ()), drivers=dict(data.get("drivers") or {}),
                   trial_configs=data.get("trial_configs"))

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"storage": self.storage, "address": self.address, "reused": dict(self.reused),
                                "experiments": list(self.experiments), "drivers": dict(self.drivers)}
        if self.trial_configs is not None:
            data["trial_configs"] = dict(self.trial_configs)
        return data

    def with_driver(self, experiment: str, max_concurrent: int, cpus_per_trial: int, machine: str) -> EngineRecord:
        """This record with one more driver's experiment, how many trials it ran at once, with how
        many CPUs each, and on what machine."""
        return dataclasses.replace(self, experiments=(*self.experiments, experiment), drivers={
            **self.drivers, experiment: {"max_concurrent": max_concurrent, "cpus_per_trial": cpus_per_trial,
                                         "machine": machine}})

    def without_reused(self, key: str) -> EngineRecord:
        """This record with trial `key` no longer listed as a copy (its run directory is gone)."""
        return dataclasses.replace(self, reused={k: v for k, v in self.reused.items() if k != key})

    def recorded(self, key: str) -> list[Any]:
        """`key` ("max_concurrent", "cpus_per_trial", "machine") of each driver that recorded it, in order."""
        return [self.drivers[name][key] for name in self.experiments if key in self.drivers.get(name, {})]


@dataclass(frozen=True)
class StudyDir:
    """Typed paths, the driver lock, engine.json and the trials of one study directory."""

    path: Path

    SPEC = "study.yaml"
    ENGINE = "engine.json"
    LOCK = "study.lock"
    TRIALS = "trials"
    TUNE = "tune"
    REPORT = "report"
    ARCHIVE = "ARCHIVE.md"

    def __init__(self, path: str | os.PathLike) -> None:
        object.__setattr__(self, "path", Path(path))

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    # --- paths ----------------------------------------------------------------------------------

    @property
    def spec_file(self) -> Path:
        return self.path / self.SPEC

    @property
    def engine_file(self) -> Path:
        return self.path / self.ENGINE

    @property
    def lock_file(self) -> Path:
        return self.path / self.LOCK

    @property
    def trials_dir(self) -> Path:
        return self.path / self.TRIALS

    @property
    def tune_dir(self) -> Path:
        """Tune's experiments when the study was given no storage."""
        return self.path / self.TUNE

    @property
    def report_dir(self) -> Path:
        return self.path / self.REPORT

    @property
    def archive_file(self) -> Path:
        return self.path / self.ARCHIVE

    def trial_dir(self, trial: Trial) -> Path:
        """trials/<arm>/seed_<k>: the trial's run directory."""
        return self.trials_dir / trial.arm / f"seed_{trial.seed}"

    def copying_dir(self, trial: Trial) -> Path:
        """Where a copy of another study's trial is made before it is renamed into `trial_dir`."""
        target = self.trial_dir(trial)
        return target.with_name(f".{target.name}.copying")

    def place_copy(self, trial: Trial, copy: Callable[[Path], None]) -> None:
        """Put a copy of another study's trial in `trial_dir`, whole or not at all: `copy(folder)`
        fills a new folder beside it (`copying_dir`; what a stopped copy left there is removed first),
        which is then renamed into place. A trial folder there already is replaced (moved aside
        first, then removed)."""
        partial, target = self.copying_dir(trial), self.trial_dir(trial)
        replaced = target.with_name(f".{target.name}.replaced")
        if replaced.exists() and not target.exists():  # a copy stopped between its two renames
            os.replace(replaced, target)
        for leftover in (partial, replaced):
            shutil.rmtree(leftover, ignore_errors=True)
        copy(partial)
        if target.exists():
            os.replace(target, replaced)
        os.replace(partial, target)
        shutil.rmtree(replaced, ignore_errors=True)

    def run(self, trial: Trial) -> RunDir:
        return RunDir(self.trial_dir(trial))

    def final_eval(self, trial: Trial) -> FinalEvalDir:
        return FinalEvalDir.of(self.run(trial))

    def run_dirs(self) -> list[Path]:
        """The trial run directories present (trials/*/seed_*), sorted."""
        return sorted(self.trials_dir.glob("*/seed_*"))

    # --- state ----------------------------------------------------------------------------------

    def is_study(self) -> bool:
        """True if study.yaml is present (the spec was written)."""
        return self.spec_file.is_file()

    def started(self) -> bool:
        """True once engine.json is written (the study started)."""
        return self.engine_file.is_file()

    def is_archive(self) -> bool:
        """True for an archive (`uav-marl study archive`): its trials are read, never trained."""
        return self.archive_file.is_file()

    def check_not_archive(self) -> StudyDir:
        """This study directory, or a one-line ConfigError if it is an archive, which no driver trains into
        (its unfinished trials have no checkpoints, and an archive is often a checkout's folder)."""
        if self.is_archive():
            raise ConfigError(f"{self.path}: is an archive of finished trials ({self.ARCHIVE}); train the rest in a "
                              f"study of its own: {self.rest_of_archive_command()}")
        return self

    def rest_of_archive_command(self) -> str:
        """The command that trains an archive's missing trials in a study of their own."""
        return f"uav-marl study run {self.spec().name} --out DIR --reuse {self.path}"

    def check_study(self) -> StudyDir:
        """This study directory, or a one-line ConfigError saying how to make one."""
        if not self.is_study():
            raise ConfigError(f"{self.path}: not a study directory (no {self.SPEC}); `uav-marl study run` makes one")
        return self

    def spec(self) -> StudySpec:
        """The spec in study.yaml, validated but not resolved again (the trials' configs are
        engine.json's, `trials`)."""
        return spec_from_dict(read_spec_file(self.spec_file), source=str(self.spec_file), resolve=False)

    def write_spec(self, spec: StudySpec) -> None:
        write_mapping(spec.to_dict(), self.spec_file)

    def read_engine(self) -> EngineRecord:
        return EngineRecord.from_dict(json.loads(self.engine_file.read_text()))

    def write_engine(self, record: EngineRecord) -> None:
        atomic_write_text(self.engine_file, json.dumps(record.to_dict(), indent=2) + "\n")

    def tune_storage(self, record: EngineRecord) -> str:
        """Where this study's drivers put their Tune experiments: the storage given when the study
        started (a cluster's shared path), else the study's own ``tune/`` folder."""
        return record.storage or str(self.tune_dir)

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the study directory for this driver: a second `study run` or `study resume` of the
        same study is refused at once (its trials would meet this one's in their run directories)."""
        lock = FileLock(self.lock_file)
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise ConfigError(f"{self.path} is in use by another `uav-marl study` driver; wait for it to end "
                              "or stop it, then resume") from None
        try:
            yield
        finally:
            lock.release()

    # --- trials ---------------------------------------------------------------------------------

    def trials(self, record: EngineRecord | None = None, strict: bool = True) -> list[Trial]:
        """The study's trials, in the spec's order, with the configs the engine resolved when the
        study started (engine.json's ``trial_configs``): a preset changed since changes nothing.

        A study from before they were kept: each trial that has run (a manifest) gets the config
        it ran, the others the spec resolved now. `strict` (a driver about to train the rest)
        refuses a study whose runs have another config than that resolution, as its unstarted
        trials would train with another config than their finished siblings.
        """
        record = self.read_engine() if record is None else record
        spec = self.spec()
        if record.trial_configs is not None:
            stored = record.trial_configs
            unknown = [trial_key(arm, seed) for arm, seed in spec.grid() if trial_key(arm, seed) not in stored]
            if unknown:
                raise ConfigError(f"{self.engine_file}: no config for {', '.join(unknown)}; {self.spec_file} names "
                                  "trials the study did not start with (edited since?)")
            return [Trial(arm, seed, train_config_from_dict(stored[trial_key(arm, seed)])) for arm, seed in spec.grid()]
        trials = []
        for trial in spec.trials():
            run = self.run(trial)
            if run.is_run():
                ran = run.config()
                if strict and training_digest(ran) != training_digest(trial.config):
                    raise ConfigError(
                        f"{run.path}: was trained with another config than {self.spec_file} resolves to now (a "
                        "preset changed since the study started); resume it with the code it started with "
                        "(manifest.json's code_revision), or start a new study with --reuse of this one")
                trial = dataclasses.replace(trial, config=ran)
            trials.append(trial)
        return trials

    def warn_if_spec_changed(self, trials: list[Trial]) -> None:
        """Log the trials whose config the spec resolves to differently now than when the study
        started (a preset changed); the study goes on with the configs it started with."""
        try:
            now = self.spec().trials()
        except ConfigError as err:
            logger.warning(f"{self.path}: the spec no longer resolves ({str(err).splitlines()[0]}); resuming with "
                           "the configs the study started with")
            return
        changed = [t.key for t, n in zip(trials, now, strict=True)
                   if training_digest(t.config) != training_digest(n.config)]
        if changed:
            logger.warning(f"{self.path}: the spec now resolves to other configs for {', '.join(changed)} "
                           "(a preset changed); resuming with the configs the study started with")

    @staticmethod
    def trial_configs(trials: list[Trial]) -> dict[str, dict[str, Any]]:
        """engine.json's ``trial_configs`` for `trials`."""
        return {t.key: train_config_to_dict(t.config) for t in trials}
