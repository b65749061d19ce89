"""The training run: chunks of whole episodes, periodic evaluation, checkpoints, resume, stopping.

Training proceeds in chunks of whole episodes (and whole training cycles), so every chunk
boundary is a consistent point: all worlds have just reset and the learner has just trained. Logs,
evaluations and checkpoints happen there. The framework's side of the run (environments, model,
one chunk of training, what a checkpoint holds for it) is the `uav_marl.train.learners.Learner` that
the run's algorithm builds. Ctrl-C (SIGINT) or SIGTERM (``kill``, a batch scheduler's pre-emption
notice, a session's end) finishes the current chunk, checkpoints and exits; a second one aborts at
once (the last checkpoint stands). A signal the process was started ignoring (SIGINT in a job a
script started with ``&``) stays ignored. A run that no signal reaches (a study's trial, in a
thread of a Ray worker) stops the same way at a stop request in its run directory
(`RunDir.request_stop`), which it removes once it has stopped.

The run directory's layout and lock are `uav_marl.train.rundir.RunDir`'s. A resume trusts only
what the run wrote: config.yaml must be the config the run recorded (a digest in the manifest,
the full config in each checkpoint), the options given with it are validated and applied only
where `RESUMABLE_FIELDS` allows, and the metrics files are put back to the checkpoint's copies.
"""

from __future__ import annotations

import datetime
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from uav_marl.config import EVAL_SCENARIOS
from uav_marl.evaluation import run_episodes
from uav_marl.policy import Policy
from uav_marl.provenance import code_revision, package_versions
from uav_marl.train.checkpoint import load_run, read_checkpoint_state
from uav_marl.train.config import (
    TrainConfig,
    config_differences,
    config_digest,
    make_train_config,
    train_config_to_dict,
)
from uav_marl.train.learners import Learner
from uav_marl.train.metrics_log import MetricsLog
from uav_marl.train.rundir import RunDir, RunDirError, sha256

logger = logging.getLogger(__name__)

StopRule = Callable[[dict[str, Any], list[dict[str, Any]]], bool]


def code_revisions(manifest: Mapping[str, Any]) -> list[str | None] | None:
    """The code revisions a run ran: its start's, then each other one a resume ran; None for a run
    whose manifest predates the record."""
    if "code_revision" not in manifest:
        return None
    return [manifest["code_revision"], *manifest.get("resumed_with_revisions", [])]


RESUMABLE_FIELDS = ("run.episodes", "run.progress", "run.keep_checkpoints")
"""What `--resume` may change: the budget (more episodes extend a run, a finished one included;
fewer stop it earlier, though not before what it has trained), the progress display and how
many checkpoints are kept. Everything else would make the resumed run a different run; it is
refused, naming the options. An extended TD3 run keeps the exploration schedule of the budget
it started with (the noise is at its end value from then on)."""


class ResumeError(RunDirError):
    """A run cannot be resumed as asked (edited config.yaml, options --resume cannot apply)."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a run at its next chunk boundary, with a checkpoint: Ctrl-C, and the
signal ``kill``, batch schedulers and session ends send first."""


class Trainer:
    """Trains one configuration into a run directory, or resumes one.

    Training and resuming hold the run directory's lock from start to end: a second writer is
    refused at once, naming the holder.
    """

    def __init__(self, config: TrainConfig, run_dir: str | Path, command: str | None = None) -> None:
        self.config = config
        self.run = RunDir(run_dir)
        self.run_dir = self.run.path
        self.manifest_path = self.run.manifest_file
        self.command = command or " ".join(sys.argv)
        self.interrupted = False
        self.resume_overrides: dict[str, Any] = {}
        self._resume_options: tuple[TrainConfig, bool] | None = None  # (config on disk, finished) until loaded

    @classmethod
    def resume(cls, run_dir: str | Path, overrides: Mapping[str, Any] | None = None) -> Trainer:
        """A trainer for the run in `run_dir` (call ``train(resume=True)`` to continue it).

        Args:
            overrides: ``section__field=value`` changes to apply on resume; only
                `RESUMABLE_FIELDS` may change, after the whole config is validated again.
        """
        run = RunDir(run_dir).check_run()
        trainer = cls(run.config(), run.path)
        trainer.manifest = run.manifest()
        trainer.resume_overrides = dict(overrides or {})
        return trainer

    # --- set-up -------------------------------------------------------------------------------

    def _start_fresh(self) -> None:
        self.run.check_new()
        if self.run.exists():
            logger.warning(f"{self.run_dir} holds a run that never reached its first checkpoint; starting it over")
        self.run.write_config(self.config)
        self.manifest = {
            "versions": package_versions(), "code_revision": code_revision(),
            "seed": self.config.run.seed, "algo": self.config.run.algo,
            "mode": self.config.run.mode, "command": self.command, "finished": False, "checkpoints": [],
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "config_sha256": config_digest(self.config),
        }

    def _latest_valid_checkpoint(self) -> dict[str, Any]:
        return self.run.latest_valid_checkpoint(self.manifest)

    def _fresh_state(self) -> dict[str, Any]:
        run = self.config.run
        return {"chunk": 0, "episodes": 0, "next_eval": run.eval_every_episodes,
                "next_checkpoint": run.checkpoint_every_episodes, "rows": {"train": 0, "eval": 0},
                "wall_seconds": 0.0}

    def _prepare_resume(self) -> tuple[dict[str, Any], dict[str, Any]] | None:
        """Check the run against its latest valid checkpoint and apply the resume options;
        returns (checkpoint entry, checkpoint state), or None when there is nothing to do."""
        run = self.run
        self.manifest = run.manifest()
        on_disk = run.config()
        entry = self._latest_valid_checkpoint()
        checkpoint = run.checkpoint(entry["name"])
        state = read_checkpoint_state(checkpoint, entry["files"])
        recorded = state["config"]
        if config_digest(on_disk) not in (config_digest(recorded), self.manifest.get("config_sha256")):
            edited = ", ".join(config_differences(recorded, on_disk))
            raise ResumeError(f"{run.config_file} was edited after the run wrote it ({edited} differ from checkpoint "
                              f"{checkpoint.name}); restore it, or give a change --resume accepts as an option "
                              f"({', '.join(RESUMABLE_FIELDS)})")
        drift = [f for f in config_differences(recorded, on_disk) if f not in RESUMABLE_FIELDS]
        if drift:
            raise ResumeError(f"{run.config_file}: {', '.join(drift)} differ from checkpoint {checkpoint.name}; "
                              "restore config.yaml")
        wanted = make_train_config(train_config_to_dict(on_disk), **self.resume_overrides)
        refused = [f for f in config_differences(on_disk, wanted) if f not in RESUMABLE_FIELDS]
        if refused:
            raise ResumeError(f"--resume continues the run as it was configured; it cannot change {', '.join(refused)} "
                              f"(it may change {', '.join(RESUMABLE_FIELDS)}); train a new run for the rest")
        done = state["trainer"]["episodes"]
        if wanted.run.episodes < done:
            raise ResumeError(f"run.episodes: got {wanted.run.episodes}; the run has already trained {done} episodes "
                              "(a run can be extended, not shortened below what it has done)")
        finished = bool(self.manifest.get("finished"))
        extended = wanted.run.episodes != on_disk.run.episodes
        if finished and wanted.run.episodes <= done:
            logger.info(f"{self.run_dir} has already finished; nothing to resume (give --run.episodes N "
                  f"above {done} to extend it)")
            return None
        if extended:
            state["trainer"].pop("total_chunks", None)  # a stop rule's end no longer stands
        self._note_code_revision()
        self.config, self._resume_options = wanted, (on_disk, finished)
        return entry, state

    def _record_resume_options(self) -> None:
        """Write the options a resume changed (config.yaml and its digest in the manifest), once its
        checkpoint has loaded: a resume refused on load leaves the run as it was, a finished one finished."""
        on_disk, finished = self._resume_options
        wanted, run = self.config, self.run
        if wanted == on_disk:
            return
        self.manifest["config_sha256"] = config_digest(wanted)
        if finished:
            self.manifest["finished"] = False
            self.manifest.pop("final_model", None)
        run.write_manifest(self.manifest)  # first the digest, then the file: a crash between leaves either
        run.write_config(wanted)
        if wanted.run.episodes != on_disk.run.episodes:
            logger.info(f"{self.run_dir}: run.episodes {on_disk.run.episodes} -> {wanted.run.episodes}")

    def _note_code_revision(self) -> None:
        """Record (with the next checkpoint) and warn when this resume runs other code than the run so far."""
        seen = code_revisions(self.manifest)
        if seen is None:  # written before runs recorded it: nothing to compare with
            return
        now, before = code_revision(), seen[-1]
        if now != before:
            logger.warning(f"{self.run_dir}: resuming with the code at {now or 'code it cannot identify'}; "
                           f"the run so far ran {before or 'code it could not identify'}")
            self.manifest.setdefault("resumed_with_revisions", []).append(now)

    # --- the run --------------------------------------------------------------------------------

    def train(self, resume: bool = False, stop: StopRule | None = None) -> Path:
        """Train to the configured number of episodes; returns the run directory.

        Args:
            resume: continue from the last valid checkpoint instead of starting afresh.
            stop: called after every evaluation with the run state and the evaluation rows;
                returning True ends the run there (it is then finished, like a completed one).

        Raises:
            RunLockedError: another process is training in this run directory.
            RunDirError: the directory cannot hold this run or cannot be resumed (one line).
        """
        if not resume:
            self.run.check_new()
        with self.run.lock(self.command):
            return self._train(resume, stop)

    def _train(self, resume: bool, stop: StopRule | None) -> Path:
        if resume:
            prepared = self._prepare_resume()
            if prepared is None:
                return self.run_dir
            entry, checkpoint_state = prepared
            logger.info(f"resuming {self.run_dir} from checkpoint {entry['name']}")
        cfg, run = self.config, self.config.run
        torch.set_num_threads(run.torch_threads)
        if resume:
            checkpoint = self.run.checkpoint(entry["name"])
            state = checkpoint_state["trainer"]
            learner = cfg.algorithm.learner(cfg, self.run, state["episodes"], checkpoint, checkpoint_state)
            self._record_resume_options()
        else:
            checkpoint = None
            self._start_fresh()
            state = self._fresh_state()
            learner = cfg.algorithm.learner(cfg, self.run, 0)
        chunk_steps, n_envs = learner.chunk_steps, learner.n_envs
        episodes_per_chunk = chunk_steps // cfg.env.episode.max_steps * run.num_worlds
        total_chunks = state.get("total_chunks") or math.ceil(run.episodes / episodes_per_chunk)
        self.manifest.update(learner.manifest_entries())
        log = MetricsLog(self.run, checkpoint=checkpoint)
        if log.counts != state["rows"]:
            raise RuntimeError(f"metrics rows {log.counts} after restoring, checkpoint says {state['rows']}")  # a bug
        bar = tqdm(total=total_chunks * chunk_steps * n_envs, initial=state["chunk"] * chunk_steps * n_envs,
                   unit="step", desc=f"{run.algo}-{run.mode}", disable=not run.progress, dynamic_ncols=True)
        try:
            finished = self._run_chunks(learner, state, log, bar, total_chunks, stop)
        finally:
            learner.close()
        if not finished:
            return self.run_dir
        final = self.run.final_model
        self.manifest.update(finished=True, final_model={"file": final.name, "sha256": sha256(final)})
        self.run.write_manifest(self.manifest)
        return self.run_dir

    def _run_chunks(self, learner: Learner, state: dict[str, Any], log: MetricsLog, bar: tqdm, total_chunks: int,
                    stop: StopRule | None) -> bool:
        """Train, evaluate and checkpoint chunk by chunk; write the final model. False: interrupted
        (a checkpoint was saved)."""
        run = self.config.run
        previous_handlers = self._install_stop_handlers()
        started = time.perf_counter() - state["wall_seconds"]
        try:
            while state["chunk"] < total_chunks and not self.interrupted:
                rows = learner.learn(bar)
                if not self.interrupted and self.run.stop_requested():
                    self.interrupted = True
                    logger.warning(f"{self.run_dir}: stop requested; saving a checkpoint after these episodes")
                state["chunk"] += 1
                state["episodes"] += len(rows)
                state["wall_seconds"] = time.perf_counter() - started
                for row in rows:
                    row["wall_seconds"] = state["wall_seconds"]
                log.add("train", rows)
                last = state["chunk"] == total_chunks
                if state["episodes"] >= state["next_eval"] or last:
                    eval_rows = self.evaluate(learner.policy(), state, learner.env_steps)
                    log.add("eval", eval_rows)
                    state["next_eval"] += run.eval_every_episodes
                    bar.set_postfix(episode=state["episodes"], eval_r_fair=f"{_mean(eval_rows, 'r_fair'):.1f}")
                    if stop is not None and stop(state, eval_rows):
                        total_chunks = state["total_chunks"] = state["chunk"]  # kept in the checkpoint
                        last = True
                if state["episodes"] >= state["next_checkpoint"] or last or self.interrupted:
                    state["rows"] = dict(log.counts)
                    self.checkpoint(learner, state)
                    state["next_checkpoint"] += run.checkpoint_every_episodes
        finally:
            for signum, handler in previous_handlers.items():
                signal.signal(signum, handler)
            bar.close()
            log.close()
        if self.interrupted:
            self.run.clear_stop_request()
            logger.warning(f"interrupted after {state['episodes']} episodes; checkpoint saved. "
                  f"Continue with: uav-marl train --resume {self.run_dir}")
            return False
        final, partial = self.run.final_model, self.run.final_model_partial
        learner.save(partial)
        with open(partial, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(partial, final)  # a reader never sees half a model
        return True

    def evaluate(self, policy: Policy, state: dict[str, Any], env_steps: int) -> list[dict[str, Any]]:
        """Deterministic `policy` on eval-a and eval-b (fixed seeds) at the current point."""
        rows = []
        for scenario in EVAL_SCENARIOS:
            episode_rows, _ = run_episodes(policy, self.config.env, scenario, self.config.run.eval_episodes)
            for row in episode_rows:
                rows.append({**row, "eval_episode": row.pop("episode"), "episode": state["episodes"],
                             "env_steps": env_steps, "wall_seconds": state["wall_seconds"]})
        return rows

    def checkpoint(self, learner: Learner, state: dict[str, Any]) -> None:
        """Save a checkpoint, record it in the manifest, and drop the oldest beyond the limit."""
        name = RunDir.checkpoint_name(state["episodes"])
        checksums = learner.checkpoint(self.run.checkpoint(name), dict(state), self.run)
        digest = config_digest(self.config)
        entries = [e for e in self.manifest["checkpoints"] if e["name"] != name]
        entries.append({"name": name, "episodes": state["episodes"], "env_steps": learner.env_steps,
                        "files": checksums, "config_sha256": digest})
        keep = self.config.run.keep_checkpoints
        dropped, self.manifest["checkpoints"] = entries[:-keep], entries[-keep:]
        self.manifest["progress"] = {"episodes": state["episodes"], "env_steps": learner.env_steps}
        self.manifest["config_sha256"] = digest
        self.run.write_manifest(self.manifest)
        for entry in dropped:
            if os.path.lexists(self.run.checkpoint_dir(entry["name"])):
                self.run.remove_checkpoint(entry["name"])  # a symlink there is unlinked, never followed

    def _install_stop_handlers(self) -> dict[int, Any]:
        """Handle `STOP_SIGNALS` (first: stop at the next chunk boundary with a checkpoint; second:
        abort); returns the handlers they replaced. Only the main thread can handle signals."""
        if threading.current_thread() is not threading.main_thread():
            return {}

        def on_stop(signum: int, frame: Any) -> None:
            if self.interrupted:
                raise KeyboardInterrupt
            self.interrupted = True
            print(f"\nuav-marl: {signal.Signals(signum).name}: finishing the current episodes, then saving a "
                  "checkpoint (Ctrl-C or SIGTERM again to abort without saving)", file=sys.stderr)

        return {signum: signal.signal(signum, on_stop) for signum in STOP_SIGNALS
                if signal.getsignal(signum) is not signal.SIG_IGN}


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    return sum(r[key] for r in rows) / max(1, len(rows))


def train(config: TrainConfig, run_dir: str | Path, command: str | None = None) -> Path:
    """Train `config` into a new run directory."""
    return Trainer(config, run_dir, command).train()


def resume(run_dir: str | Path, **overrides: Any) -> Path:
    """Continue the run in `run_dir` from its last valid checkpoint.

    Args:
        **overrides: changes of `RESUMABLE_FIELDS` as ``run__episodes=N`` etc. (validated;
            any other change is refused).
    """
    return Trainer.resume(run_dir, overrides).train(resume=True)


def load_run_model(run_dir: str | Path) -> tuple[Any, TrainConfig]:
    """The run's final model (or its latest valid checkpoint) and its config, verified."""
    model, config, _ = load_run(run_dir)
    return model, config
