"""A study's finished trials, packed to outlive the machine that trained them (`uav-marl study archive`).

A study's directory lives on one machine; when that machine is lost between sessions, so are its
trials, finished ones included. An archive is a study directory that holds only what the finished
trials' results need, small enough to commit (under 1 MB per trial at 3 x 256), and the curves so
far of those still training:

::

    study.yaml                   the study's spec
    engine.json                  the study's engine record (the trials' resolved configs; the drivers
                                 of each archiving, earlier ones first), so that
                                 `uav-marl study report ARCHIVE` writes the report of what is here
    ARCHIVE.md                   what is in the archive and what is not, trial by trial (written
                                 first, so that no driver trains into a half-written archive)
    trials/<arm>/seed_<k>/       each finished, evaluated trial's run directory without its
        config.yaml                checkpoints, TensorBoard logs and lock files
        manifest.json              (its final_model entry names final_policy.zip, with the trained
                                   model's checksum as trained_sha256)
        metrics/                   (a trial still training: these three alone)
        final_policy.zip           the parameters the final model acts with
                                   (`uav_marl.train.acting_policy`; a BenchMARL model, a policy
                                   already, is kept whole as final_model.zip)
        final_eval/

The acting policy is what evaluation, animation and analysis load (`load_policy` on the trial),
and it acts exactly as the trained model; the critics, target networks and optimizer states that
only training needs (nine tenths of a TD3 model's bytes) are left out. An archive written before
this kept whole models; archiving into it again replaces them by their acting policies.

Another study takes these trials with ``--reuse ARCHIVE`` on any machine (they train the same, so
they are copied, not trained again), and its report reads them from their final evaluation's cache
(keyed by the trained model's checksum); `uav-marl study report ARCHIVE` reports them too (the
trials not archived as not finished). A trial still training keeps only its curve so far
(config.yaml, manifest.json, metrics/): without its checkpoints it cannot be resumed from the
archive, only trained again elsewhere, but the report shows how far it had come. Archiving again
replaces such a curve with the trial's longer one, or with the finished trial, and never with a
shorter one (a study lost with its machine and started again). An archived trial cannot be
trained further (`uav-marl train` on it says that no checkpoint is left). ARCHIVE.md says what is
there, trial by trial, and which finished trials the study took from another with ``--reuse`` (and from
where) rather than trained.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

from uav_marl.config import ConfigError, atomic_write_text, sha256
from uav_marl.study.reuse import continued_record
from uav_marl.study.spec import Trial
from uav_marl.study.status import trial_state
from uav_marl.study.studydir import StudyDir, trial_done
from uav_marl.train import acting_policy
from uav_marl.train.rundir import RunDir

logger = logging.getLogger(__name__)

ARCHIVED = "archived"
"""ARCHIVE.md's line for a trial archived whole."""


def curve_paths(run: RunDir) -> list[Path]:
    """The files and folders of a trial still training that an archive keeps: its curve so far."""
    return [run.config_file, run.manifest_file, run.metrics_dir]


def archived_paths(run: RunDir) -> list[Path]:
    """The files and folders of a finished trial that an archive keeps, besides its final model
    (`_copy_finished`)."""
    return [*curve_paths(run), run.final_eval_dir]


def archive_study(study_dir: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Copy `study_dir`'s finished, evaluated trials into the archive `out` (see the module).

    `out` is new, empty, or an archive of the same study: trials it holds stay, newly finished ones
    are added (each copied beside, then renamed into place, so a stopped archive is never half a
    trial). A trial in both whose final model differs is an error: the two studies did not train it
    the same. The study may be running: a trial is archived only once it is finished and evaluated.

    Returns `out`.
    """
    source = StudyDir(Path(study_dir)).check_study()
    if source.is_archive():
        raise ConfigError(f"{source}: is an archive already; archive the study it came from")
    if not source.started():
        raise ConfigError(f"{source}: the study has not started; nothing to archive")
    archive = StudyDir(Path(out))
    if archive.path.resolve() == source.path.resolve():
        raise ConfigError("study archive: give another directory than the study's own")
    spec = source.spec()
    if archive.is_study():
        if archive.spec().to_dict() != spec.to_dict():
            raise ConfigError(f"{archive}: holds another study ('{archive.spec().name}'); give a new or empty "
                              "directory, or that study's archive")
    elif archive.path.exists() and any(archive.path.iterdir()):
        raise ConfigError(f"{archive}: is not empty and holds no study; give a new or empty directory")
    trials = source.trials(strict=False)
    for trial in trials:  # before anything is written: a failed archive leaves the old one as it was
        _check_same_model(source.run(trial), archive.run(trial))
    archive.path.mkdir(parents=True, exist_ok=True)
    archive.write_spec(spec)
    if not archive.is_archive():  # marked before its engine.json lands, so that no driver ever trains into it
        atomic_write_text(archive.archive_file, f"# Archive of the study '{spec.name}'\n\nBeing written by "
                          f"`uav-marl study archive` from `{source.path}`.\n")
    engine = source.read_engine()
    archive.write_engine(continued_record(engine, spec, [archive.path]) if archive.started() else engine)
    states = {}
    for trial in trials:
        line = _archive_trial(source, archive, trial, trial_state(source, trial, engine))
        if line == ARCHIVED and trial.key in engine.reused:  # said here too, not only in the report
            line += f" (copied into the study with --reuse from {engine.reused[trial.key]})"
        states[trial.key] = line
    atomic_write_text(archive.archive_file, _listing(source, archive, states))
    return archive.path


def _archive_trial(source: StudyDir, archive: StudyDir, trial: Trial, state: str) -> str:
    """Archive one trial of `source`, in `state` (`status.trial_state`; see the module); returns its line in
    ARCHIVE.md."""
    run, kept = source.run(trial), archive.run(trial)
    if trial_done(kept):  # the same model as the study's (`_check_same_model`, before any trial)
        _slim(kept, archive, trial)
        return ARCHIVED
    if trial_done(run):
        _copy_finished(run, archive, trial, _acting_policy_of(run))
        return ARCHIVED
    if kept.is_run() and (not run.is_run() or run.checkpoint_episodes() < kept.checkpoint_episodes()):
        return (f"curve so far kept from an earlier archive ({kept.checkpoint_episodes()} episodes; the study's trial: "
                f"{state})")
    if run.is_run() and not run.finished():
        _copy_trial(run, archive, trial, curve_paths(run))
        if kept.finished():  # it finished while being copied: a finished manifest without its model
            shutil.rmtree(kept.path)
            return "not archived: it finished while being archived (archive again to take it whole)"
        return f"curve so far: {state} (not resumable from here)"
    return f"not archived: {state}"


def _check_same_model(run: RunDir, kept: RunDir) -> None:
    """A ConfigError if the archive's finished trial (`kept`) differs from the study's (`run`) finished one."""
    if trial_done(kept) and run.finished() and run.trained_model_sha256() != kept.trained_model_sha256():
        raise ConfigError(f"{kept.path}: its final model differs from {run.path}'s; the two studies did not train "
                          "this trial the same (another code revision?); archive into a new directory")


def _slim(kept: RunDir, archive: StudyDir, trial: Trial) -> None:
    """Replace the whole final model of a trial archived before acting policies were kept by its
    acting policy; one that cannot be read stays as it is, with a warning (the trial is archived)."""
    try:
        policy = _acting_policy_of(kept)
    except ConfigError as err:  # a config of another version, a damaged model
        logger.warning(f"{kept.path}: its final model is kept whole ({(str(err).splitlines() or [''])[0]})")
        return
    if policy is not None:
        _copy_finished(kept, archive, trial, policy)


def _acting_policy_of(run: RunDir) -> bytes | None:
    """The acting-policy file of a finished run's final model (None: the manifest names an acting
    policy already, or the algorithm has none and the model is kept whole); the model is verified
    against the manifest first."""
    if run.manifest()["final_model"]["file"] == run.final_policy.name:
        return None
    config = run.config()
    if not config.algorithm.acting_parameters:
        return None
    model = run.read_model()
    loaded = config.algorithm.load_model(model.path, config, model.data)
    return acting_policy.write_acting_policy(loaded, config, model.trained_sha256)


def _copy_finished(run: RunDir, archive: StudyDir, trial: Trial, policy: bytes | None) -> None:
    """Copy a finished, evaluated trial to its place in `archive` (whole or not at all): the
    `archived_paths`, and its final model as `policy` (`_acting_policy_of`; None: as it is)."""
    manifest = run.manifest()
    model_file = run.path / manifest["final_model"]["file"]

    def copy(folder: Path) -> None:
        _copy_paths(run, folder, archived_paths(run))
        target = RunDir(folder)
        if policy is None:
            shutil.copy2(model_file, folder / model_file.name)
        else:
            target.final_policy.write_bytes(policy)
            manifest["final_model"] = {"file": target.final_policy.name, "sha256": sha256(target.final_policy),
                                       "trained_sha256": run.trained_model_sha256(manifest)}
            target.write_manifest(manifest)

    archive.place_copy(trial, copy)


def _copy_paths(run: RunDir, folder: Path, paths: list[Path]) -> None:
    """Copy `paths` of `run` into the new folder `folder`, where they lie in the run."""
    folder.mkdir(parents=True)
    for path in paths:
        target = folder / path.relative_to(run.path)
        if path.is_dir():
            shutil.copytree(path, target)
        else:
            shutil.copy2(path, target)


def _copy_trial(run: RunDir, archive: StudyDir, trial: Trial, paths: list[Path]) -> None:
    """Copy `paths` of `run` to the trial's place in `archive` (whole or not at all; what was there
    before is replaced)."""

    archive.place_copy(trial, lambda folder: _copy_paths(run, folder, paths))


def _listing(source: StudyDir, archive: StudyDir, states: dict[str, str]) -> str:
    kept = sum(state.startswith(ARCHIVED) for state in states.values())
    rows = "\n".join(f"| {key} | {state} |" for key, state in states.items())
    return (f"# Archive of the study '{source.spec().name}'\n\n"
            f"Written by `uav-marl study archive` from `{source.path}`: {kept} of {len(states)} trials, the finished "
            "and evaluated ones, without their checkpoints and TensorBoard logs and with their final models cut to "
            "the parameters they act with (final_policy.zip; BenchMARL's, policies already, whole), and the curves "
            "so far of those "
            f"still training. Another study takes the finished ones with `--reuse {archive.path}`; the others are "
            "trained there from the start (without checkpoints a trial in training here could not resume).\n\n"
            f"| trial | state when archived |\n|---|---|\n{rows}\n")
