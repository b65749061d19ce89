"""On-station R_fair (issue 26, point 6): the mean R_fair from the first step at which every UAV
is within its hotspot's radius, checked by hand on a made-up episode and on hover_oracle."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from uav_marl import make_config
from uav_marl.core.episode import EpisodeMetrics


def fake_step(r_fair: list[float], distances: list[list[float]]) -> SimpleNamespace:
    """A step of B worlds with 2 UAVs each at the given distances east of their hotspot centres."""
    d = np.asarray(distances, dtype=float)
    centre = np.zeros((*d.shape, 2))
    position = np.stack([d, np.zeros_like(d)], axis=-1)
    r = np.asarray(r_fair, dtype=float)
    return SimpleNamespace(reward=np.stack([r, r], axis=-1), r_fair=r, sum_throughput_mbps=r,
                           uav_position=position, hotspot_centre=centre)


def test_on_station_r_fair_by_hand():
    metrics = EpisodeMetrics(make_config().metrics, station_radius=50.0)
    # World 0 arrives at step 2 (both UAVs within 50 m), leaves again at step 3: still counted.
    # World 1 never has both UAVs within 50 m at once.
    episode = [([10.0, 1.0], [[90.0, 10.0], [60.0, 40.0]]),
               ([12.0, 2.0], [[55.0, 20.0], [10.0, 70.0]]),
               ([20.0, 3.0], [[50.0, 30.0], [80.0, 10.0]]),
               ([18.0, 4.0], [[70.0, 10.0], [60.0, 60.0]])]
    for r_fair, distances in episode:
        metrics.add(fake_step(r_fair, distances))
    means = metrics.means()
    assert means["arrival_step"][0] == 2 and np.isnan(means["arrival_step"][1])
    assert means["r_fair_on_station"][0] == (20.0 + 18.0) / 2 and np.isnan(means["r_fair_on_station"][1])
    assert means["r_fair"][0] == (10 + 12 + 20 + 18) / 4
    metrics.reset()
    assert metrics.means() == {}


def test_without_a_radius_nothing_changes():
    metrics = EpisodeMetrics(make_config().metrics)
    metrics.add(fake_step([1.0], [[0.0, 0.0]]))
    assert set(metrics.means()) == {"reward", "r_fair", "sum_throughput_mbps"}


def test_hover_oracle_reaches_about_22_once_on_station():
    from uav_marl.controllers import make_controller
    from uav_marl.evaluation import run_episodes

    config = make_config()
    rows, _ = run_episodes(make_controller("hover_oracle", config), config, "eval-a", 2, seed=0)
    for row in rows:
        # Arrival takes a while from the evaluation starts, so the whole-episode mean is lower.
        assert 0 < row["arrival_step"] < config.episode.max_steps
        assert 21.0 < row["r_fair_on_station"] < 23.0 and row["r_fair"] < row["r_fair_on_station"]
