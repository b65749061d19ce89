"""The final evaluation of a trial, cached in its run directory.

``final_eval/`` (`FinalEvalDir`) holds ``episodes.csv`` (K episodes per evaluation scenario on the
fixed evaluation seed, with every metric of `run_episodes`, on-station R_fair included),
``sweep.csv`` (the wind-speed sweep) and ``info.json`` (K, the trained model's checksum, which an
archive's acting policy of it keeps (`RunDir.trained_model_sha256`), the budget
the run spent: episodes, environment steps, gradient updates, wall-clock, and when it was
evaluated, `evaluated_at`: a file's mtime does not survive a git checkout). A cache whose K or
model checksum differ, or whose episodes lack the on-station metrics (written before they
existed), is recomputed; the evaluation is deterministic, so the other numbers come out the same.
"""

from __future__ import annotations

import datetime
import json
import time
from pathlib import Path
from typing import Any

from uav_marl.config import EVAL_SCENARIOS, atomic_write_text
from uav_marl.core.episode import ON_STATION_METRICS
from uav_marl.evaluation import EVAL_SEED, SWEEP_SPEEDS, evaluate, wind_sweep
from uav_marl.evaluation_dir import write_frame
from uav_marl.study.studydir import FinalEvalDir
from uav_marl.train.config import TrainConfig
from uav_marl.train.policy import TrainedPolicy
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import load_run_model

FINAL_EPISODES = 10
"""Episodes per scenario of the final evaluation (the report's --episodes default)."""
SWEEP_EPISODES = 3
"""Episodes per (speed, scenario) of the sweep."""


def gradient_steps(model: Any, config: TrainConfig) -> int:
    """Gradient updates the model made, as its algorithm counts them (`Algorithm.gradient_updates`)."""
    return config.algorithm.gradient_updates(model, config)


def final_evaluation(run_dir: str | Path, episodes: int = FINAL_EPISODES,
                     sweep_speeds: tuple[float, ...] = SWEEP_SPEEDS,
                     sweep_episodes: int = SWEEP_EPISODES) -> dict[str, Any]:
    """Evaluate a finished run's final model (or reuse the cache); returns info.json's content."""
    run = RunDir(run_dir)
    manifest = run.manifest()
    if not manifest.get("finished"):
        raise RuntimeError(f"{run}: the run has not finished; resume it before its final evaluation")
    folder = FinalEvalDir.of(run)
    wanted = {"episodes": episodes, "seed": EVAL_SEED, "sweep_speeds": list(sweep_speeds),
              "sweep_episodes": sweep_episodes, "model_sha256": run.trained_model_sha256(manifest)}
    if folder.complete():
        info = folder.info()
        if all(info.get(k) == v for k, v in wanted.items()) and _has_on_station(folder.episodes_file):
            return info
    folder.info_file.unlink(missing_ok=True)  # the cache is incomplete until the new info.json lands
    started = time.perf_counter()
    model, config = load_run_model(run.path)
    policy = TrainedPolicy(model, config.run.mode, config.run.algo)
    frame = evaluate({"trained": policy}, config.env, EVAL_SCENARIOS, episodes=episodes, seed=EVAL_SEED)
    sweep = wind_sweep({"trained": policy}, config.env, sweep_speeds, EVAL_SCENARIOS, sweep_episodes, EVAL_SEED)
    folder.path.mkdir(exist_ok=True)
    write_frame(frame.drop(columns="policy"), folder.episodes_file)
    write_frame(sweep.drop(columns="policy"), folder.sweep_file)
    train_rows = run.train_metrics()
    info = {**wanted, "algo": config.run.algo, "mode": config.run.mode, "train_episodes": len(train_rows),
            "env_steps": int(model.num_timesteps), "gradient_steps": gradient_steps(model, config),
            "wall_seconds": float(train_rows["wall_seconds"].iloc[-1]) if len(train_rows) else 0.0,
            "evaluation_seconds": time.perf_counter() - started,
            "evaluated_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
    atomic_write_text(folder.info_file, json.dumps(info, indent=2) + "\n")
    return info


def _has_on_station(episodes_file: Path) -> bool:
    """Whether a cached episodes.csv has the on-station metrics (one written before them has not)."""
    with open(episodes_file) as handle:
        header = handle.readline().strip().split(",")
    return set(ON_STATION_METRICS) <= set(header)
