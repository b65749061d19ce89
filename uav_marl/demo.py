"""`uav-marl demo`: the README's main job.

Trains TD3 and PPO (centralized) on the chosen preset as a one-seed study through the study
engine (Ray Tune, one core and one torch thread per trial, both side by side), evaluates both
with every registered controller on eval-a, eval-b and random starts (plus the wind-speed sweep),
writes the reproduction report, and the study report in the format of `uav-marl study report`.
A second call with the same output folder reuses finished trials and resumes interrupted ones.
"""

from __future__ import annotations

import os
from pathlib import Path

from uav_marl.config import atomic_write_text
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.evaluation import SWEEP_SPEEDS, run_evaluation
from uav_marl.report import report_from_folders
from uav_marl.study.engine import run_study
from uav_marl.study.report import write_study_report
from uav_marl.study.spec import spec_from_dict
from uav_marl.study.studydir import StudyDir
from uav_marl.train.policy import load_policy

ALGORITHMS = ("td3", "ppo")


def demo_spec(preset: str, seed: int) -> dict:
    """The demo as a study: one centralized arm per algorithm, one seed."""
    return {"name": "demo", "train_preset": preset, "seeds": [seed],
            "arms": {algo: {"run": {"algo": algo, "mode": "centralized"}} for algo in ALGORITHMS},
            "compare": [list(ALGORITHMS)]}


def run_demo(out: str | os.PathLike = "demo-output", preset: str = "quick", seed: int = 0, episodes: int = 5) -> Path:
    """Train, evaluate and report; returns the path of report.md."""
    out = Path(out)
    spec = spec_from_dict(demo_spec(preset, seed), source="demo")
    study = run_study(spec, out / "study")
    runs = {trial.arm: StudyDir(study).run(trial) for trial in spec.trials()}
    config = runs["td3"].config().env
    policies = {algo: load_policy(run.path, name=algo) for algo, run in runs.items()}
    policies.update({name: make_controller(name, config) for name in CONTROLLERS})
    evaluation = run_evaluation(policies, config, {a: a for a in ALGORITHMS}, out / "evaluation", episodes=episodes,
                                sweep_speeds=SWEEP_SPEEDS, sweep_episodes=2)
    study_report = write_study_report(study, episodes=episodes)
    report = report_from_folders(evaluation, [run.path for run in runs.values()], out / "report")
    link = Path(os.path.relpath(study_report, report.parent)).as_posix()
    atomic_write_text(report, report.read_text() + (
        f"\nThe same runs as a one-seed study: [{link}]({link}), in the format of `uav-marl study report` "
        "(with one seed its intervals are degenerate; `uav-marl study run comparison` gives the answer).\n"))
    return report
