"""Time-to-target: the R_fair a training run must reach, measured against hover_oracle.

A run reaches its target at the first evaluation point where its evaluation R_fair is at least
`TARGET_FRACTION` of hover_oracle's on every evaluation scenario (eval-a and eval-b, the trainer's
evaluation episodes on the fixed evaluation seed). The benchmarks (`bench.time_to_target`) and
the study report use this one definition.
"""

from __future__ import annotations

import numpy as np

from uav_marl.config import EVAL_SCENARIOS, EnvConfig
from uav_marl.controllers import make_controller
from uav_marl.evaluation import run_episodes

TARGET_FRACTION = 0.95
"""The target: this share of hover_oracle's R_fair on every evaluation scenario."""


def hover_reference(config: EnvConfig, episodes: int) -> dict[str, float]:
    """hover_oracle's mean R_fair on eval-a and eval-b, on the trainer's evaluation episodes."""
    oracle = make_controller("hover_oracle", config)
    return {s: float(np.mean([r["r_fair"] for r in run_episodes(oracle, config, s, episodes)[0]]))
            for s in EVAL_SCENARIOS}


def hover_targets(config: EnvConfig, episodes: int, fraction: float = TARGET_FRACTION) -> dict[str, float]:
    """{scenario: target R_fair}: `fraction` of hover_oracle's (`hover_reference`)."""
    return {s: fraction * value for s, value in hover_reference(config, episodes).items()}


def first_reaching(points: np.ndarray, values: np.ndarray, targets: np.ndarray) -> float:
    """The first of `points` (ascending) at which every column of `values` (points x tasks)
    reaches its target, or inf if none does."""
    reached = np.all(values >= targets[None, :], axis=1)
    return float(points[np.argmax(reached)]) if reached.any() else float("inf")
