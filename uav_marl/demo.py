"""`uav-marl demo`: the README's main job.

Trains TD3 and PPO (centralized) on the chosen preset, evaluates both with the four
controllers on eval-a, eval-b and random starts (plus the wind-speed sweep), and writes the
report. The two trainings run side by side in their own processes, one core and one torch
thread each. Finished runs in the output folder are reused and interrupted ones resumed, so
a second call with the same seed reproduces (or completes) the first.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.evaluation import run_evaluation
from uav_marl.report import report_from_folders
from uav_marl.train.checkpoint import read_manifest
from uav_marl.train.config import load_train_config, make_train_config, save_train_config
from uav_marl.train.policy import load_policy

ALGORITHMS = ("td3", "ppo")


def _train_command(run_dir: Path, config_file: Path) -> list[str] | None:
    """The command that brings `run_dir` to completion, or None if it is already complete."""
    base = [sys.executable, "-m", "uav_marl.cli", "train"]
    manifest = run_dir / "manifest.json"
    if not manifest.exists():
        return [*base, "--preset", str(config_file), "--run-dir", str(run_dir), "--run.no-progress"]
    if load_train_config(run_dir / "config.yaml") != load_train_config(config_file):
        raise RuntimeError(f"{run_dir} holds a run with another configuration; choose another --out")
    return None if read_manifest(manifest).get("finished") else [*base, "--resume", str(run_dir)]


def _episodes_done(run_dir: Path) -> int:
    path = run_dir / "metrics" / "train.csv"
    return max(0, sum(1 for _ in open(path)) - 1) if path.exists() else 0


def train_runs(out: Path, preset: str, seed: int) -> dict[str, Path]:
    """Train (or resume, or reuse) one run per algorithm under out/runs; in parallel on >= 2 cores."""
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    runs, commands = {}, {}
    for algo in ALGORITHMS:
        config = make_train_config(preset, run__algo=algo, run__mode="centralized", run__seed=seed,
                                   run__progress=False)
        config_file = runs_dir / f"{algo}.yaml"
        save_train_config(config, config_file)
        runs[algo] = runs_dir / algo
        command = _train_command(runs[algo], config_file)
        if command is not None:
            commands[algo] = (command, config.run.episodes)
    parallel = (os.cpu_count() or 1) >= 2
    # One bar per run, both driven from here by polling the runs' metrics files.
    bars = {algo: tqdm(total=episodes, desc=f"train {algo.upper()}", unit="episode", position=i)
            for i, (algo, (_, episodes)) in enumerate(commands.items())}
    pending = list(commands.items())
    active: dict[str, subprocess.Popen] = {}
    logs = {}
    try:
        while pending or active:
            while pending and (parallel or not active):
                algo, (command, _) = pending.pop(0)
                logs[algo] = open(runs_dir / f"{algo}.log", "a")  # noqa: SIM115 - closed below
                active[algo] = subprocess.Popen(command, stdout=logs[algo], stderr=subprocess.STDOUT)
            time.sleep(1.0)
            for algo, bar in bars.items():
                bar.n = min(_episodes_done(runs[algo]), commands[algo][1])
                bar.refresh()
            for algo, process in list(active.items()):
                if process.poll() is not None:
                    logs[algo].close()
                    del active[algo]
                    if process.returncode != 0:
                        tail = (runs_dir / f"{algo}.log").read_text()[-2000:]
                        raise RuntimeError(f"training {algo} failed (exit {process.returncode}):\n{tail}")
    finally:
        for bar in bars.values():
            bar.close()
    return runs


def run_demo(out: str | os.PathLike = "demo-output", preset: str = "quick", seed: int = 0, episodes: int = 5) -> Path:
    """Train, evaluate and report; returns the path of report.md."""
    out = Path(out)
    runs = train_runs(out, preset, seed)
    config = load_train_config(runs["td3"] / "config.yaml").env
    policies = {algo: load_policy(run, name=algo) for algo, run in runs.items()}
    policies.update({name: make_controller(name, config) for name in CONTROLLERS})
    evaluation = run_evaluation(policies, config, {a: a for a in ALGORITHMS}, out / "evaluation", episodes=episodes,
                                sweep_speeds=(0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0), sweep_episodes=2)
    return report_from_folders(evaluation, list(runs.values()), out / "report")
