"""Per-step and per-episode summaries of the reported metrics (SPEC section 5)."""

from __future__ import annotations

import numpy as np

from uav_marl.config import MetricsConfig
from uav_marl.core.radio import hotspot_distance, jain_index, rate_percentile, service_availability
from uav_marl.core.reward import team_reward
from uav_marl.core.world import WorldStep

BASIC_METRICS = ("reward", "r_fair", "sum_throughput_mbps")
"""Cheap enough to track on every training step."""
DETAILED_METRICS = (*BASIC_METRICS, "rate_p5_mbps", "rate_median_mbps", "jain_index", "service_availability",
                    "hotspot_distance_m", "drift_m")
"""Everything the evaluation reports."""


def step_metrics(step: WorldStep, config: MetricsConfig, detailed: bool = False) -> dict[str, np.ndarray]:
    """The step's metrics per world (each of shape (B,)); 'reward' is the mean over agents."""
    out = {"reward": team_reward(step.reward), "r_fair": step.r_fair,
           "sum_throughput_mbps": step.sum_throughput_mbps}
    if detailed:
        rates = step.ue_rate_mbps
        out.update(
            rate_p5_mbps=rate_percentile(rates, 5.0),
            rate_median_mbps=rate_percentile(rates, 50.0),
            jain_index=jain_index(rates),
            service_availability=service_availability(rates, step.ue_sinr_db, config.rate_threshold_mbps,
                                                      config.sinr_threshold_db),
            hotspot_distance_m=hotspot_distance(step.uav_position, step.hotspot_centre).mean(axis=-1),
            drift_m=step.drift.mean(axis=-1),
        )
    return out


class EpisodeMetrics:
    """Running means over an episode's transitions (the reset state is not a transition)."""

    def __init__(self, config: MetricsConfig, detailed: bool = False) -> None:
        self.config = config
        self.detailed = detailed
        self.reset()

    def reset(self) -> None:
        self.sums: dict[str, np.ndarray] = {}
        self.steps = 0

    def add(self, step: WorldStep) -> None:
        metrics = step_metrics(step, self.config, self.detailed)
        if self.sums:
            for name, value in metrics.items():
                self.sums[name] += value
        else:
            self.sums = {name: np.array(value, dtype=np.float64) for name, value in metrics.items()}
        self.steps += 1

    def means(self) -> dict[str, np.ndarray]:
        """Mean of each metric per world, (B,) arrays; empty before the first transition."""
        return {name: total / self.steps for name, total in self.sums.items()}
