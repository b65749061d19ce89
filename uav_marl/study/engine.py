"""The study engine: every trial of a spec as a Ray Tune function trainable around the Trainer.

Each trial trains an ordinary run directory (``DIR/trials/<arm>/seed_<k>/``) with the same
Trainer as ``uav-marl train``; the Trainer's `stop` hook reports metrics to Tune at every
evaluation. The run directories are the study's only state: checksummed, pickle-free and
exactly resumable. A study is never restored from Tune's (pickled) experiment state: each
driver, `study run` or `study resume`, starts a fresh Tune experiment with a name of its own for
the trials that have no final evaluation yet, and each of them resumes its run directory exactly,
as ``train --resume`` does. So a study directory handed over by someone else runs no code of
theirs, a kill at any moment leaves nothing half-restorable, and a resume may change
`max_concurrent` (engine.json records each driver's).

A driver's first Ctrl-C or SIGTERM lets its trials checkpoint before it stops
(`uav_marl.study.stopping`).

The study directory's layout, its lock and engine.json are `uav_marl.study.studydir.StudyDir`'s.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import logging
import os
import tempfile
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import psutil

from uav_marl.config import ConfigError
from uav_marl.provenance import cpu_model
from uav_marl.study.final_eval import FINAL_EPISODES, final_evaluation
from uav_marl.study.progress import StudyProgress
from uav_marl.study.reuse import continued_record, finished_trials_by_config, reuse_trials, sources_used
from uav_marl.study.spec import StudySpec, Trial, load_spec
from uav_marl.study.stopping import GracefulStop, clear_stop_requests
from uav_marl.study.studydir import EngineRecord, StudyDir
from uav_marl.train.config import train_config_from_dict, train_config_to_dict
from uav_marl.train.rundir import LegacyCheckpointError, RunDir
from uav_marl.train.runner import Trainer

try:
    import ray
    from ray import tune
except ImportError:  # the study extra is optional; `require_study_extra` says how to install it
    ray = tune = None

logger = logging.getLogger(__name__)

INSTALL_HINT = "the study engine needs Ray Tune and rliable: pip install 'uav-marl[study]'"
CPUS_PER_TRIAL = 1
"""CPUs Tune gives each trial (and torch threads: the trials' run.torch_threads)."""


def require_study_extra() -> None:
    """Raise a one-line error naming the extra to install if Ray Tune or rliable is missing."""
    if tune is None or importlib.util.find_spec("rliable") is None:
        raise ConfigError(INSTALL_HINT)


def _eval_metrics(state: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any]:
    by_scenario: dict[str, list[float]] = {}
    for row in rows:
        by_scenario.setdefault(row["scenario"], []).append(row["r_fair"])
    metrics = {f"r_fair_{s.replace('-', '_')}": sum(v) / len(v) for s, v in by_scenario.items()}
    metrics["r_fair"] = sum(r["r_fair"] for r in rows) / max(1, len(rows))
    return {"episodes": state["episodes"], "wall_seconds": state["wall_seconds"], **metrics}


def train_trial(params: dict[str, Any]) -> None:
    """The Tune trainable: train (or resume) one trial's run directory, then evaluate it."""
    run = RunDir(params["run_dir"])
    config = train_config_from_dict(params["config"])

    def hook(state: dict[str, Any], rows: list[dict[str, Any]]) -> bool:
        tune.report(_eval_metrics(state, rows))  # no Tune checkpoint: the run directory is the state
        return False

    if run.stop_requested():  # its driver was stopped (`uav_marl.study.stopping`) before this trial began
        return
    if run.exists() and not (run.is_run() and (run.manifest().get("checkpoints") or run.finished())):
        run.empty_keeping_stop_request()  # died before its first checkpoint: a fresh start is the same run
    if run.is_run() and not run.finished():
        try:
            Trainer.resume(run.path).train(resume=True, stop=hook)
        except LegacyCheckpointError:
            run.empty_keeping_stop_request()  # pickled state is never loaded; from the same seed it is the same run
    if not run.is_run():
        Trainer(config, run.path, command=f"uav-marl study (trial {params['arm']}/seed_{params['seed']})").train(
            stop=hook)
    if not run.finished() or run.stop_requested():  # stopped by its driver: the next one evaluates it
        return
    final_evaluation(run.path, episodes=params.get("final_episodes", FINAL_EPISODES))
    run.clear_stop_request()  # one that came during the evaluation came too late to matter
    tune.report({"done": True, **run.manifest().get("progress", {})})


def ray_temp_dir(study_dir: Path) -> Path:
    """The temporary folder of the private Ray a driver of `study_dir` starts: one per study, short
    (Ray's socket paths must fit 107 bytes), so that a later driver can find and stop the processes
    of a Ray whose driver was killed (`stop_stale_ray`)."""
    digest = hashlib.sha256(str(study_dir).encode()).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / f"uav-marl-ray-{digest}"


def stop_stale_ray(study_dir: Path) -> int:
    """Kill what is left of a private Ray that an earlier, killed driver of `study_dir` started
    (found by its temporary folder); returns how many processes were stopped. Called with the
    study lock held, so no live driver owns them."""
    marker = str(ray_temp_dir(study_dir))
    stale = []
    for process in psutil.process_iter(["cmdline"]):
        with contextlib.suppress(psutil.Error):
            if process.pid != os.getpid() and marker in " ".join(process.info["cmdline"] or []):
                stale.append(process)
    for process in stale:
        with contextlib.suppress(psutil.Error):
            process.kill()
    psutil.wait_procs(stale, timeout=10)
    if stale:
        logger.warning(f"stopped {len(stale)} processes of a Ray left behind by a killed driver of {study_dir}")
    return len(stale)


def _init_ray(address: str | None, max_concurrent: int, study_dir: Path) -> bool:
    """Start (or join) Ray unless this process already did; True if this call connected."""
    if ray.is_initialized():
        return False
    if address:
        kwargs: dict[str, Any] = {"address": address}
    else:  # "local" starts a private Ray even if a `ray start` cluster runs on this machine
        stop_stale_ray(study_dir)
        kwargs = {"address": "local", "num_cpus": max_concurrent, "_temp_dir": str(ray_temp_dir(study_dir))}
    ray.init(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
             configure_logging=False, **kwargs)
    return True


def _tuner_args(storage: str, name: str, max_concurrent: int) -> dict[str, Any]:
    run_config = tune.RunConfig(name=name, storage_path=storage, verbose=0,
                                failure_config=tune.FailureConfig(max_failures=2))
    return {"run_config": run_config,
            "tune_config": tune.TuneConfig(max_concurrent_trials=max_concurrent, reuse_actors=False,
                                           trial_dirname_creator=_trial_dirname)}


def experiment_name(study: str) -> str:
    """A Tune experiment name that no other driver uses, on any storage: the study's name, the
    start time and a random suffix."""
    return f"{study}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"


def _trial_dirname(trial: Any) -> str:
    params = trial.config["trial"]
    return f"{params['arm']}-seed_{params['seed']}"


def _param_space(trials: list[Trial], study: StudyDir) -> dict[str, Any]:
    grid = [{"arm": t.arm, "seed": t.seed, "run_dir": str(study.trial_dir(t).resolve()),
             "config": train_config_to_dict(t.config)} for t in trials]
    return {"trial": tune.grid_search(grid)}


def study_trial(params: dict[str, Any]) -> None:
    """Tune's grid puts each trial's parameters under "trial"."""
    train_trial(params["trial"])


def _trainable() -> Any:
    return tune.with_resources(study_trial, {"cpu": CPUS_PER_TRIAL})


def _run(trials: list[Trial], pending: list[Trial], study: StudyDir, tuner: Any, show_progress: bool,
         connected: bool) -> Path:
    study_dir = study.path
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"  # Ctrl-C is GracefulStop's; Tune's restore hint does not apply
    results = None
    with GracefulStop(study, pending) as stop:
        try:
            if show_progress:
                with StudyProgress([study.trial_dir(t) for t in trials], [t.config.run.episodes for t in trials]):
                    results = tuner.fit()
            else:
                results = tuner.fit()
        except KeyboardInterrupt:  # a second signal, or the end of the wait: Tune's loop is left
            results = None
        finally:
            stop.closing()
            if connected:  # a Ray this call started (or joined) is let go again
                ray.shutdown()
    if results is None:
        raise stop.interrupted(aborted=True) from None
    failed = [r for r in results if r.error is not None]
    if stop.requested:
        raise stop.interrupted(aborted=False, failed=[str(r.error) for r in failed])
    if failed:
        raise RuntimeError(f"{len(failed)} of {len(pending)} trials failed; first error: {failed[0].error}")
    return study_dir


def _launch(spec: StudySpec, trials: list[Trial], study: StudyDir, engine: EngineRecord, max_concurrent: int | None,
            progress: bool, address: str | None) -> Path:
    """Train every trial of `trials` that has no final evaluation yet, in a new Tune experiment of
    this driver's own; each resumes its run directory, if it has one. engine.json records the
    experiment and how many trials it runs at once."""
    clear_stop_requests(study, trials)  # left by the last driver, stopped
    pending = [t for t in trials if not study.final_eval(t).complete()]
    if not pending:
        logger.info(f"{study}: every trial has finished")
        return study.path
    concurrency = max_concurrent or os.cpu_count() or 1
    connected = _init_ray(address, concurrency, study.path)
    name = experiment_name(spec.name)
    engine = engine.with_driver(name, concurrency, CPUS_PER_TRIAL, f"{cpu_model()}, {os.cpu_count()} cores")
    study.write_engine(engine)
    tuner = tune.Tuner(_trainable(), param_space=_param_space(pending, study),
                       **_tuner_args(study.tune_storage(engine), name, concurrency))
    return _run(trials, pending, study, tuner, progress, connected)


def check_max_concurrent(max_concurrent: int | None) -> None:
    if max_concurrent is not None and max_concurrent < 1:
        raise ConfigError(f"--max-concurrent must be at least 1 (trials at once), got {max_concurrent}")


def run_study(spec: str | os.PathLike | StudySpec, out: str | os.PathLike | None = None, address: str | None = None,
              storage: str | None = None, max_concurrent: int | None = None, progress: bool = True,
              reuse: str | os.PathLike | Sequence[str | os.PathLike] = ()) -> Path:
    """Run every trial of `spec` into `out` (default ``studies/<name>``); returns the study directory.

    Args:
        spec: a StudySpec, a preset name or a YAML/JSON spec file.
        out: the study directory; it must be new or hold the same spec (then it is resumed).
        address: an existing Ray cluster to join (``ray start --head`` prints it); default: a
            private local Ray on this machine.
        storage: Tune's storage (a shared path or bucket URI); required with `address`, as Ray
            needs storage that every node sees. The study directory must then be shared too.
        max_concurrent: trials at once (default: the CPU count of this machine, with `address` too: give
            it to use a cluster's CPUs).
        progress: show the study's progress bar.
        reuse: other study directories (one, or several in order of preference): each of their
            finished, evaluated trials whose config trains the same as one of this study's trials
            (`training_digest`: equal but for the other algorithms' sections) is copied
            instead of trained again (the Trainer is deterministic, so the copy is what this code's
            training would give if the other study ran the same code on the same kind of CPU: math
            kernels round differently on another; its wall-clock is the other study's). Only when
            the study starts; engine.json lists the copies and the report marks them. An archive
            (`uav-marl study archive`) is read as any study.
    """
    require_study_extra()
    check_max_concurrent(max_concurrent)
    spec = spec if isinstance(spec, StudySpec) else load_spec(spec)
    given = [reuse] if isinstance(reuse, str | os.PathLike) else list(reuse)
    sources = [Path(r).resolve() for r in given]
    for name, source in zip(given, sources, strict=True):
        if not StudyDir(source).is_study():
            raise ConfigError(f"--reuse {name}: not a study directory (no {StudyDir.SPEC})")
    study = StudyDir(Path(out or Path("studies") / spec.name).resolve())
    study_dir = study.path
    if study_dir.exists() and not study_dir.is_dir():
        raise ConfigError(f"--out {study_dir}: is a file, not a folder; give a new or empty folder")
    if address and not storage:
        raise ConfigError("--address needs --storage: a path or bucket URI that every node of the cluster sees "
                          "(Ray needs shared storage across nodes since 2.7)")
    study.check_not_archive()
    if study.started():
        stored = study.spec()
        if stored.to_dict() != spec.to_dict():
            raise FileExistsError(f"{study_dir} holds another study ('{stored.name}'); choose another --out, or "
                                  f"continue that one with `uav-marl study resume {study_dir}`")
        if sources:
            raise ConfigError(f"--reuse applies when a study starts; {study_dir} has started (resume it "
                              "without --reuse)")
        return resume_study(study_dir, max_concurrent=max_concurrent, progress=progress, address=address)
    if study_dir in sources:
        raise ConfigError("--reuse: give another study's directory than --out")
    if study.is_study():
        raise FileExistsError(f"{study_dir} holds a study that never started; remove it or choose another --out")
    if study_dir.exists() and any(study_dir.iterdir()):
        raise FileExistsError(f"{study_dir} is not empty and holds no study; choose another --out")
    study_dir.mkdir(parents=True, exist_ok=True)
    with study.lock():
        return _start(spec, study, storage, address, max_concurrent, progress, sources)


def _start(spec: StudySpec, study: StudyDir, storage: str | None, address: str | None,
           max_concurrent: int | None, progress: bool, sources: Sequence[Path]) -> Path:
    finished: dict[str, Path] = {}
    for source in reversed(sources):  # the first source given wins a config that several hold
        finished |= finished_trials_by_config(source)
    study.write_spec(spec)
    trials = spec.trials()
    reused = reuse_trials(trials, study, finished)
    if sources:
        logger.info(f"reused {len(reused)} of {len(trials)} trials from {', '.join(map(str, sources))}")
    engine = EngineRecord(storage=storage, address=address, reused=reused, trial_configs=study.trial_configs(trials))
    supplied = sources_used(trials, reused, finished)
    engine = continued_record(engine, spec, [s for s in sources if s in supplied])  # only where a trial came from
    study.write_engine(engine)
    return _launch(spec, trials, study, engine, max_concurrent, progress, address)


def resume_study(study_dir: str | os.PathLike, max_concurrent: int | None = None, progress: bool = True,
                 address: str | None = None) -> Path:
    """Continue an interrupted study: finished trials stay, interrupted ones resume exactly.

    Only the study directory is read: the spec, engine.json and the run directories, never a
    Tune experiment's state. `max_concurrent` may differ from the study's start.
    """
    require_study_extra()
    check_max_concurrent(max_concurrent)
    study = StudyDir(Path(study_dir).resolve())
    if not study.started():
        raise ConfigError(f"{study}: not a study directory (no {StudyDir.ENGINE}); start one with `uav-marl study run`")
    study.check_not_archive()
    with study.lock():
        return _resume(study, max_concurrent, progress, address)


def _resume(study: StudyDir, max_concurrent: int | None, progress: bool, address: str | None) -> Path:
    engine = study.read_engine()
    spec = study.spec()
    trials = study.trials(engine)
    if engine.trial_configs is not None:
        study.warn_if_spec_changed(trials)
    for trial in trials:
        if not study.trial_dir(trial).exists():
            copied = engine.reused.get(trial.key)
            engine = engine.without_reused(trial.key)
            origin = f" (was copied from {copied})" if copied else ""
            logger.warning(f"{trial.key}: no run directory in {study}{origin}; training it from the start")
    return _launch(spec, trials, study, engine, max_concurrent, progress, address or engine.address)
