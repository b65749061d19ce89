"""`--reuse`: copying another study's finished trials into a new study, and the record of where they came from.

A trial is copied when its resolved config trains the same (`training_digest`); the copy lands whole
or not at all, its checkpoints and final model hard links to the origin's. engine.json's `reused`
names each copy's origin back to the study that trained it (`copy_provenance`), and a study started
from an archive of its own spec keeps that archive's record of its drivers (`continued_record`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

from uav_marl.config import ConfigError
from uav_marl.study.spec import StudySpec, Trial
from uav_marl.study.studydir import EngineRecord, StudyDir, trial_done
from uav_marl.train.config import training_digest
from uav_marl.train.rundir import RunDir

logger = logging.getLogger(__name__)

COPIED_THERE = ", copied there from "
"""Between the steps of a `copy_provenance`."""


def finished_trials_by_config(source: Path) -> dict[str, Path]:
    """{training digest: run directory} of `source`'s finished, evaluated trials; a trial whose
    config this code cannot read (another version's fields) is skipped with a warning."""
    finished: dict[str, Path] = {}
    for run_dir in StudyDir(source).run_dirs():
        run = RunDir(run_dir)
        try:
            if trial_done(run):
                finished.setdefault(training_digest(run.config()), run_dir)
        except (ConfigError, OSError, ValueError) as err:
            logger.warning(f"--reuse: skipping {run_dir} ({str(err).splitlines()[0]})")
    return finished


def _link_or_copy(origin: RunDir, source: str, target: str) -> None:
    """Hard-link a file of `origin` that is never written again once in place (a checkpoint's or
    the final model: written beside, then renamed), else copy it (an archive's acting policy, under
    1 MB, among them); copy where no link can go."""
    if Path(source) == origin.final_model or origin.checkpoints_dir in Path(source).parents:
        try:
            os.link(source, target)
            return
        except OSError:  # another file system, or one without hard links
            pass
    shutil.copy2(source, target)


def recorded_copies(source: Path) -> dict[str, str]:
    """{trial key: origin} of the trials study `source` had itself copied in with `--reuse` (its
    engine.json's `reused`); empty where it records none or cannot be read (said in a warning)."""
    study = StudyDir(source)
    if not study.started():
        return {}
    try:
        return dict(study.read_engine().reused)
    except (OSError, ValueError) as err:
        logger.warning(f"--reuse: {study.engine_file} unreadable ({err}); its trials' own origins are not recorded")
        return {}


def copy_provenance(origin: Path, recorded: Mapping[str, str]) -> str:
    """Where a trial copied from run directory `origin` comes from: `origin`, and, where its study
    had itself copied it in with `--reuse` (`recorded`: that study's `recorded_copies`), where from;
    so a study continued from its archive on a new machine still names the study that trained each trial."""
    earlier = recorded.get(f"{origin.parent.name}/{origin.name}")
    if earlier is None:
        return str(origin)
    if earlier == str(origin) or earlier.startswith(f"{origin}{COPIED_THERE}"):  # an archive, its study's own source
        return earlier
    return f"{origin}{COPIED_THERE}{earlier}"


def copied_from_study(provenance: str) -> str:
    """The study directory a copy was taken from: the first step of its `copy_provenance`
    ("<study>/trials/<arm>/seed_<k>[, copied there from ...]"), or the whole text where it names no run directory."""
    first = Path(provenance.split(COPIED_THERE)[0])
    return str(first.parents[2]) if len(first.parts) > 3 and first.parent.parent.name == "trials" else provenance


def reuse_trials(trials: list[Trial], study: StudyDir, finished: dict[str, Path]) -> dict[str, str]:
    """Copy the `finished` trials (`finished_trials_by_config`) into the `trials` that train the
    same; each copy lands whole or not at all (copied beside, then renamed). The
    checkpoints and the final model, nearly all of a study's run's bytes, are hard links to the origin's.

    Returns {"<arm>/seed_<k>": the source run directory (`copy_provenance`)} of the copies.
    """
    copies, recorded = {}, {}
    for trial in trials:
        origin = finished.get(training_digest(trial.config))
        if origin is None:
            continue
        study.place_copy(trial, functools.partial(
            shutil.copytree, origin, copy_function=functools.partial(_link_or_copy, RunDir(origin))))
        source = origin.parents[2]  # <study>/trials/<arm>/seed_<k>
        if source not in recorded:  # each source's engine.json is read once
            recorded[source] = recorded_copies(source)
        copies[trial.key] = copy_provenance(origin, recorded[source])
    return copies


def sources_used(trials: list[Trial], copies: Mapping[str, str], finished: dict[str, Path]) -> set[Path]:
    """The study directories that supplied at least one of the `copies` (`reuse_trials`) from `finished`."""
    return {finished[training_digest(t.config)].parents[2] for t in trials if t.key in copies}


def continued_record(engine: EngineRecord, spec: StudySpec, sources: Sequence[Path]) -> EngineRecord:
    """`engine` with the drivers of the `sources` that hold this same study (its archive, or the
    study itself on another machine) before its own: a study continued on a new machine from its
    archive still says where, and how many at a time, its earlier trials ran. A source whose record
    cannot be read is left out, with a warning."""
    experiments, drivers = [], {}
    for source in sources:
        other = StudyDir(source)
        try:
            if not (other.started() and other.spec().to_dict() == spec.to_dict()):
                continue
            earlier = other.read_engine()
        except (ConfigError, OSError, ValueError) as err:
            logger.warning(f"{source}: its drivers' record is left out ({str(err).splitlines()[0]})")
            continue
        experiments += [name for name in earlier.experiments if name not in (*experiments, *engine.experiments)]
        drivers |= {name: driver for name, driver in earlier.drivers.items() if name not in drivers}
    if experiments:
        logger.info(f"{spec.name}: continued from {len(experiments)} earlier drivers' record")
    return dataclasses.replace(engine, experiments=(*experiments, *engine.experiments),
                               drivers={**drivers, **engine.drivers})
