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
"""Everything the training-time evaluation logs (the columns of a run's eval.csv)."""
ON_STATION_METRICS = ("r_fair_on_station", "arrival_step")
"""R_fair once every UAV is on station, and when that happened: what the paper's "about 22" is in
this model (hover_oracle holds 21.6-22.3 after arrival, while no controller reaches it as an
average over the whole episode from the evaluation starts). A UAV is on station when its
horizontal distance to its hotspot's centre is within the hotspot's radius (the UEs' disc); the
episode's arrival step is the first step at which every UAV is, and ``r_fair_on_station`` the mean
R_fair over that step and every later one, whether the UAVs stay or not. Both are NaN in an
episode that never arrives. `EpisodeMetrics` tracks them when given a ``station_radius``."""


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
    """Running means over an episode's transitions (the reset state is not a transition).

    Args:
        config: the metrics' thresholds.
        detailed: track every metric of `DETAILED_METRICS`, not only `BASIC_METRICS`.
        station_radius: if given (m, the hotspots' radius), also track `ON_STATION_METRICS`.
    """

    def __init__(self, config: MetricsConfig, detailed: bool = False, station_radius: float | None = None) -> None:
        self.config = config
        self.detailed = detailed
        self.station_radius = station_radius
        self.reset()

    def reset(self) -> None:
        self.sums: dict[str, np.ndarray] = {}
        self.steps = 0
        self.arrival: np.ndarray | None = None
        self.on_station_sum: np.ndarray | None = None

    def add(self, step: WorldStep) -> None:
        metrics = step_metrics(step, self.config, self.detailed)
        if self.sums:
            for name, value in metrics.items():
                self.sums[name] += value
        else:
            self.sums = {name: np.array(value, dtype=np.float64) for name, value in metrics.items()}
        if self.station_radius is not None:
            self._track_arrival(step)
        self.steps += 1

    def _track_arrival(self, step: WorldStep) -> None:
        if self.arrival is None:
            self.arrival = np.full(step.r_fair.shape, np.nan)
            self.on_station_sum = np.zeros(step.r_fair.shape)
        on_station = (hotspot_distance(step.uav_position, step.hotspot_centre) <= self.station_radius).all(axis=-1)
        self.arrival[np.isnan(self.arrival) & on_station] = self.steps
        self.on_station_sum += np.where(np.isnan(self.arrival), 0.0, step.r_fair)

    def means(self) -> dict[str, np.ndarray]:
        """Mean of each metric per world, (B,) arrays; empty before the first transition."""
        means = {name: total / self.steps for name, total in self.sums.items()}
        if self.arrival is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                means["r_fair_on_station"] = self.on_station_sum / (self.steps - self.arrival)
            means["arrival_step"] = self.arrival.copy()
        return means
