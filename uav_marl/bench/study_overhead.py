"""The study engine's overhead per trial: `uav-marl study run` against `uav-marl train`.

Both run the same quick TD3 trials (shortened) as fresh processes, one at a time; the study's
final evaluations, work that a plain run does not do, are subtracted. What is left is the
engine: starting Ray and Tune, a worker process per trial, reporting at every evaluation, and
Tune's experiment snapshots.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from uav_marl.bench.timing import machine_description
from uav_marl.bench.writer import write_benchmarks
from uav_marl.study.spec import spec_from_dict
from uav_marl.study.studydir import StudyDir
from uav_marl.tables import markdown_table
from uav_marl.train.config import save_train_config

CLI = [sys.executable, "-m", "uav_marl.cli"]
QUICK_EPISODES = 960
"""Episodes of a whole quick trial, the yardstick of the overhead."""


def _timed(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def engine_overhead(episodes: int = 80, eval_every: int = 16, seeds: int = 2, preset: str = "quick") -> dict[str, Any]:
    """Seconds per trial that the engine adds to `seeds` shortened TD3 trials of `preset`."""
    run = {"episodes": episodes, "eval_every_episodes": eval_every, "checkpoint_every_episodes": 4 * eval_every,
           "progress": False}
    spec = {"name": "overhead", "train_preset": preset, "seeds": list(range(seeds)), "overrides": {"run": run},
            "arms": {"td3": {"run": {"algo": "td3", "mode": "centralized"}}}}
    trials = spec_from_dict(spec).trials()
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        direct = []
        for trial in trials:
            config_file = root / f"direct_{trial.seed}.yaml"
            save_train_config(trial.config, config_file)
            direct.append(_timed([*CLI, "train", "--preset", str(config_file), "--run-dir",
                                  str(root / f"direct_{trial.seed}")]))
        (root / "spec.yaml").write_text(yaml.safe_dump(spec))
        engine = _timed([*CLI, "study", "run", str(root / "spec.yaml"), "--out", str(root / "study"),
                         "--max-concurrent", "1"])
        evaluation = sum(StudyDir(root / "study").final_eval(t).info()["evaluation_seconds"] for t in trials)
    per_trial = (engine - evaluation - sum(direct)) / seeds
    quick_trial = sum(direct) / seeds * QUICK_EPISODES / episodes
    return {"trials": seeds, "episodes per trial": episodes, "reports per trial": episodes // eval_every,
            "train s (sum)": sum(direct), "study s": engine, "final evaluations s": evaluation,
            "overhead s per trial": per_trial, "quick TD3 trial s (scaled)": quick_trial,
            "overhead % of a quick trial": 100 * per_trial / quick_trial}


def run_study_overhead(out: str | os.PathLike = "BENCHMARKS.md", **kwargs: Any) -> str:
    """Measure the engine overhead and write the 'study-overhead' block of BENCHMARKS.md."""
    row = engine_overhead(**kwargs)
    body = "\n\n".join([
        f"Machine: {machine_description()}.",
        "Study engine overhead per trial: `uav-marl study run` (local Ray, one trial at a time) against "
        "`uav-marl train` for the same shortened quick TD3 trials, each a fresh process; the study's final "
        "evaluations are subtracted. The quick trial it is compared with is the plain runs' time scaled to "
        f"{QUICK_EPISODES} episodes. Target: at most 5%.",
        markdown_table([row]),
    ])
    write_benchmarks(out, body, block="study-overhead")
    return body
