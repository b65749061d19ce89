"""The training run: chunks of whole episodes, periodic evaluation, checkpoints, resume, Ctrl-C.

Training proceeds in chunks of whole episodes (and whole training cycles), so every chunk
boundary is a consistent point: all worlds have just reset and SB3 has just trained. Logs,
evaluations and checkpoints happen there. Ctrl-C finishes the current chunk, checkpoints and
exits; a second Ctrl-C aborts at once (the last checkpoint stands).

Run directory::

    config.yaml            the resolved TrainConfig (env included)
    manifest.json          versions, seed, command, progress, checkpoints with checksums
    metrics/train.csv      one row per training episode
    metrics/eval.csv       one row per evaluation episode (eval-a, eval-b) at each evaluation point
    tb/                    TensorBoard logs (our metrics and SB3's losses)
    checkpoints/ckpt_*/    model.zip, replay_buffer.npz (TD3), state.pkl
    final_model.zip        the trained model
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure as configure_sb3_logger
from tqdm import tqdm

import uav_marl
from uav_marl.config import EVAL_SCENARIOS
from uav_marl.evaluation import run_episodes
from uav_marl.train.algorithms import algorithm_class, build_model, learn_cadence, td3_cadence
from uav_marl.train.checkpoint import (
    CheckpointError,
    load_checkpoint,
    read_manifest,
    save_checkpoint,
    sha256,
    verify_checkpoint,
    write_manifest,
)
from uav_marl.train.config import TrainConfig, load_train_config, save_train_config
from uav_marl.train.envs import make_vec_env
from uav_marl.train.metrics_log import MetricsLog
from uav_marl.train.policy import TrainedPolicy

StopRule = Callable[[dict[str, Any], list[dict[str, Any]]], bool]


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on."""
    import gymnasium
    import numpy
    import pettingzoo
    import stable_baselines3
    import supersuit

    return {"python": platform.python_version(), "uav_marl": uav_marl.__version__, "numpy": numpy.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__, "pettingzoo": pettingzoo.__version__,
            "stable_baselines3": stable_baselines3.__version__, "supersuit": getattr(supersuit, "__version__", "?")}


class EpisodeRecorder(BaseCallback):
    """Collects a row per finished training episode (one per world) and drives the progress bar."""

    def __init__(self, agents_per_world: int, episode_offset: int, bar: tqdm | None) -> None:
        super().__init__()
        self.agents_per_world = agents_per_world
        self.episodes = episode_offset
        self.bar = bar
        self.rows: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        sigma = getattr(self.model, "exploration_sigma", math.nan)
        for index in range(0, len(infos), self.agents_per_world):
            metrics = infos[index].get("episode_metrics")
            if metrics is not None:
                self.episodes += 1
                self.rows.append({"episode": self.episodes, "env_steps": self.num_timesteps,
                                  "world": index // self.agents_per_world, "exploration_sigma": sigma, **metrics})
        if self.bar is not None:
            self.bar.update(len(infos))
        return True

    def pop_rows(self) -> list[dict[str, Any]]:
        rows, self.rows = self.rows, []
        return rows


class Trainer:
    """Trains one configuration into a run directory, or resumes one."""

    def __init__(self, config: TrainConfig, run_dir: str | Path, command: str | None = None) -> None:
        self.config = config
        self.run_dir = Path(run_dir)
        self.command = command or " ".join(sys.argv)
        self.interrupted = False
        self.manifest_path = self.run_dir / "manifest.json"

    @classmethod
    def resume(cls, run_dir: str | Path) -> Trainer:
        """A trainer for the run in `run_dir` (call ``train(resume=True)`` to continue it)."""
        run_dir = Path(run_dir)
        trainer = cls(load_train_config(run_dir / "config.yaml"), run_dir)
        trainer.manifest = read_manifest(trainer.manifest_path)
        return trainer

    # --- set-up -------------------------------------------------------------------------------

    def _start_fresh(self) -> None:
        if self.manifest_path.exists():
            raise FileExistsError(f"{self.run_dir} already holds a run; resume it with --resume "
                                  f"{self.run_dir} or choose another --run-dir")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        save_train_config(self.config, self.run_dir / "config.yaml")
        self.manifest = {
            "versions": package_versions(), "seed": self.config.run.seed, "algo": self.config.run.algo,
            "mode": self.config.run.mode, "command": self.command, "finished": False, "checkpoints": [],
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        }

    def _latest_valid_checkpoint(self) -> dict[str, Any]:
        problems = []
        for entry in reversed(self.manifest["checkpoints"]):
            try:
                verify_checkpoint(self.run_dir / "checkpoints" / entry["name"], entry["files"])
                for problem in problems:
                    print(f"uav-marl: skipped {problem}", file=sys.stderr)
                return entry
            except CheckpointError as err:
                problems.append(str(err))
        raise CheckpointError(f"{self.run_dir}: no valid checkpoint to resume from"
                              + (": " + "; ".join(problems) if problems else " (none was written)"))

    def _fresh_state(self) -> dict[str, Any]:
        run = self.config.run
        return {"chunk": 0, "episodes": 0, "next_eval": run.eval_every_episodes,
                "next_checkpoint": run.checkpoint_every_episodes, "rows": {"train": 0, "eval": 0},
                "wall_seconds": 0.0}

    # --- the run --------------------------------------------------------------------------------

    def train(self, resume: bool = False, stop: StopRule | None = None) -> Path:
        """Train to the configured number of episodes; returns the run directory.

        Args:
            resume: continue from the last valid checkpoint instead of starting afresh.
            stop: called after every evaluation with the run state and the evaluation rows;
                returning True ends the run there (it is then finished, like a completed one).
        """
        cfg, run = self.config, self.config.run
        if resume:
            self.manifest = read_manifest(self.manifest_path)
            if self.manifest.get("finished"):
                print(f"uav-marl: {self.run_dir} has already finished; nothing to resume", file=sys.stderr)
                return self.run_dir
        torch.set_num_threads(run.torch_threads)
        venv = make_vec_env(cfg)
        if resume:
            entry = self._latest_valid_checkpoint()
            model, state = load_checkpoint(self.run_dir / "checkpoints" / entry["name"], entry["files"],
                                           run.algo, venv)
        else:
            self._start_fresh()
            model, state = build_model(cfg, venv), self._fresh_state()
        model.set_logger(configure_sb3_logger(str(self.run_dir / "tb" / "sb3"), ["tensorboard"]))
        n_envs = venv.num_envs
        chunk_steps = learn_cadence(cfg, n_envs)
        episodes_per_chunk = chunk_steps // cfg.env.episode.max_steps * run.num_worlds
        total_chunks = state.get("total_chunks") or math.ceil(run.episodes / episodes_per_chunk)
        if run.algo == "td3":
            train_freq, gradient_steps = td3_cadence(cfg.td3, n_envs, cfg.env.episode.max_steps)
            self.manifest["update_cadence"] = {
                "train_freq_vector_steps": train_freq, "gradient_steps": gradient_steps,
                "update_to_data": gradient_steps / (train_freq * n_envs)}
        log = MetricsLog(self.run_dir, counts=state["rows"] if resume else None)
        bar = tqdm(total=total_chunks * chunk_steps * n_envs, initial=state["chunk"] * chunk_steps * n_envs,
                   unit="step", desc=f"{run.algo}-{run.mode}", disable=not run.progress, dynamic_ncols=True)
        recorder = EpisodeRecorder(cfg.agents_per_world, state["episodes"], bar)
        previous_handler = self._install_interrupt_handler()
        started = time.perf_counter() - state["wall_seconds"]
        try:
            while state["chunk"] < total_chunks and not self.interrupted:
                # Each chunk is one SB3 learn() call; SB3's progress fraction restarts with every call,
                # which is harmless while learning rates and clip ranges are constants, as here.
                model.learn(chunk_steps * n_envs, reset_num_timesteps=False, callback=recorder, progress_bar=False)
                state["chunk"] += 1
                state["episodes"] = recorder.episodes
                state["wall_seconds"] = time.perf_counter() - started
                rows = recorder.pop_rows()
                for row in rows:
                    row["wall_seconds"] = state["wall_seconds"]
                log.add("train", rows)
                last = state["chunk"] == total_chunks
                if state["episodes"] >= state["next_eval"] or last:
                    eval_rows = self.evaluate(model, state, model.num_timesteps)
                    log.add("eval", eval_rows)
                    state["next_eval"] += run.eval_every_episodes
                    bar.set_postfix(episode=state["episodes"], eval_r_fair=f"{_mean(eval_rows, 'r_fair'):.1f}")
                    if stop is not None and stop(state, eval_rows):
                        total_chunks = state["total_chunks"] = state["chunk"]  # kept in the checkpoint
                        last = True
                if state["episodes"] >= state["next_checkpoint"] or last or self.interrupted:
                    state["rows"] = dict(log.counts)
                    self.checkpoint(model, venv, state)
                    state["next_checkpoint"] += run.checkpoint_every_episodes
        finally:
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
            bar.close()
            log.close()
        if self.interrupted:
            print(f"uav-marl: interrupted after {state['episodes']} episodes; checkpoint saved. "
                  f"Continue with: uav-marl train --resume {self.run_dir}", file=sys.stderr)
            return self.run_dir
        final = self.run_dir / "final_model.zip"
        partial = self.run_dir / ".final_model.tmp.zip"
        model.save(partial)
        with open(partial, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(partial, final)  # a reader never sees half a model
        self.manifest.update(finished=True, final_model={"file": final.name, "sha256": sha256(final)})
        write_manifest(self.manifest_path, self.manifest)
        return self.run_dir

    def evaluate(self, model: BaseAlgorithm, state: dict[str, Any], env_steps: int) -> list[dict[str, Any]]:
        """Deterministic policy on eval-a and eval-b (fixed seeds) at the current point."""
        policy = TrainedPolicy(model, self.config.run.mode, self.config.run.algo)
        rows = []
        for scenario in EVAL_SCENARIOS:
            episode_rows, _ = run_episodes(policy, self.config.env, scenario, self.config.run.eval_episodes)
            for row in episode_rows:
                rows.append({**row, "eval_episode": row.pop("episode"), "episode": state["episodes"],
                             "env_steps": env_steps, "wall_seconds": state["wall_seconds"]})
        return rows

    def checkpoint(self, model: BaseAlgorithm, venv: Any, state: dict[str, Any]) -> None:
        """Save a checkpoint, record it in the manifest, and drop the oldest beyond the limit."""
        name = f"ckpt_{state['episodes']:09d}"
        folder = self.run_dir / "checkpoints" / name
        checksums = save_checkpoint(folder, model, venv, dict(state))
        entries = [e for e in self.manifest["checkpoints"] if e["name"] != name]
        entries.append({"name": name, "episodes": state["episodes"], "env_steps": model.num_timesteps,
                        "files": checksums})
        keep = self.config.run.keep_checkpoints
        dropped, self.manifest["checkpoints"] = entries[:-keep], entries[-keep:]
        self.manifest["progress"] = {"episodes": state["episodes"], "env_steps": model.num_timesteps}
        write_manifest(self.manifest_path, self.manifest)
        for entry in dropped:
            old = self.run_dir / "checkpoints" / entry["name"]
            if old.exists():
                shutil.rmtree(old)

    def _install_interrupt_handler(self) -> Any:
        if threading.current_thread() is not threading.main_thread():
            return None

        def on_interrupt(signum: int, frame: Any) -> None:
            if self.interrupted:
                raise KeyboardInterrupt
            self.interrupted = True
            print("\nuav-marl: interrupted; finishing the current episodes, then saving a checkpoint "
                  "(Ctrl-C again to abort without saving)", file=sys.stderr)

        return signal.signal(signal.SIGINT, on_interrupt)


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    return sum(r[key] for r in rows) / max(1, len(rows))


def train(config: TrainConfig, run_dir: str | Path, command: str | None = None) -> Path:
    """Train `config` into a new run directory."""
    return Trainer(config, run_dir, command).train()


def resume(run_dir: str | Path) -> Path:
    """Continue the run in `run_dir` from its last valid checkpoint."""
    return Trainer.resume(run_dir).train(resume=True)


def load_run_model(run_dir: str | Path) -> tuple[BaseAlgorithm, TrainConfig]:
    """The run's final model (or its latest valid checkpoint) and its config, verified."""
    run_dir = Path(run_dir)
    trainer = Trainer.resume(run_dir)
    final = trainer.manifest.get("final_model")
    if final:
        path = run_dir / final["file"]
        if not path.is_file() or sha256(path) != final["sha256"]:
            raise CheckpointError(f"{path}: missing or corrupted (checksum differs from the manifest)")
    else:
        entry = trainer._latest_valid_checkpoint()
        path = run_dir / "checkpoints" / entry["name"] / "model.zip"
    model = algorithm_class(trainer.config.run.algo).load(path, device="cpu")
    return model, trainer.config
