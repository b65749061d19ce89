"""SINR, rates and metrics: a hand-computed case, fading statistics, and the paper's operating point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uav_marl import World, make_config
from uav_marl.core.channel import FadingBlocks, rician_power_gains
from uav_marl.core.geometry import move_to_action
from uav_marl.core.radio import jain_index, rate_percentile, service_availability


def two_uav_static_world(**extra):
    """Two UAVs right above two single-UE hotspots; every random part off."""
    cfg = make_config("deterministic", n_uavs=2, hotspots__ues_per_hotspot=1, hotspots__radius=1e-6,
                      hotspots__speed=0.0, channel__los="always", **extra)
    world = World(cfg)
    step = world.reset(seed=0, uav_positions=np.array(cfg.hotspots.centres))
    return cfg, world, step


def test_hand_computed_sinr_and_rate_two_uavs():
    # Hotspots at (-350, -550) and (350, 550); each UAV is right above its UE (d_2D = 0).
    # Serving: d_3D = 100 - 1.5 = 98.5 m, PL = 22 log10(98.5) + 28 + 20 log10(2) = 77.8762 dB
    #   -> rx = 43 - 77.8762 = -34.8762 dBm.
    # Interferer: d_2D = sqrt(700^2 + 1100^2) = 1303.840 m, d_3D = sqrt(1303.840^2 + 98.5^2) = 1307.555 m,
    #   below d'_BP = 1320.9 m -> PL = 22 log10(1307.555) + 34.0206 = 102.5826 dB -> rx = -59.5826 dBm.
    # Noise: -114 + 10 log10(5) = -107.0103 dBm. SINR = -34.8762 - 10 log10(10^-5.95826 + 10^-10.70103)
    #   = -34.8762 + 59.5825 = 24.7063 dB = 295.66; rate = 5 log2(1 + 295.66) = 41.07 Mbps (one UE per UAV).
    _, _, step = two_uav_static_world()
    d3_serving = 98.5
    d2_int = math.hypot(700.0, 1100.0)
    d3_int = math.hypot(d2_int, 98.5)
    pl_serving = 22 * math.log10(d3_serving) + 28 + 20 * math.log10(2.0)
    pl_int = 22 * math.log10(d3_int) + 28 + 20 * math.log10(2.0)
    noise_mw = 10 ** ((-114 + 10 * math.log10(5.0)) / 10)
    sinr = 10 ** ((43 - pl_serving) / 10) / (10 ** ((43 - pl_int) / 10) + noise_mw)
    assert 10 * math.log10(sinr) == pytest.approx(24.7063, abs=1e-3)
    np.testing.assert_allclose(step.ue_sinr_db[0, :, 0], 10 * math.log10(sinr), rtol=0, atol=1e-6)
    rate = 5.0 * math.log2(1 + sinr)
    assert rate == pytest.approx(41.07, abs=0.01)
    np.testing.assert_allclose(step.ue_rate_mbps[0, :, 0], rate, rtol=1e-9)
    assert step.r_fair[0] == pytest.approx(2 * math.log10(rate), rel=1e-9)
    assert step.sum_throughput_mbps[0] == pytest.approx(2 * rate, rel=1e-9)
    assert step.reward[0, 0] == pytest.approx(1 / (1 + math.exp(-0.25 * (2 * math.log10(rate) - 20))), rel=1e-9)


def test_nlos_and_never_modes_use_the_nlos_law():
    _, _, step = two_uav_static_world(**{"channel.los": "never"})
    # NLoS serving: 119.1379 + 37.22 (log10 98.5 - 3) = 81.8612 dB; interferer 119.1379 + 37.22 (log10 1307.555 - 3)
    pl_s = 119.13793 + 37.22 * (math.log10(98.5) - 3)
    pl_i = 119.13793 + 37.22 * (math.log10(math.hypot(math.hypot(700, 1100), 98.5)) - 3)
    noise_mw = 10 ** ((-114 + 10 * math.log10(5.0)) / 10)
    sinr = 10 ** ((43 - pl_s) / 10) / (10 ** ((43 - pl_i) / 10) + noise_mw)
    np.testing.assert_allclose(step.ue_sinr_db[0, :, 0], 10 * math.log10(sinr), atol=1e-3)


def test_one_uav_has_no_interference():
    cfg = make_config("deterministic", n_uavs=1, hotspots__ues_per_hotspot=1, hotspots__radius=1e-6,
                      hotspots__speed=0.0, channel__los="always")
    step = World(cfg).reset(seed=0, uav_positions=np.array(cfg.hotspots.centres))
    snr_db = 43 - (22 * math.log10(98.5) + 34.0206) + 107.0103
    assert step.ue_sinr_db[0, 0, 0] == pytest.approx(snr_db, abs=1e-3)


def test_fading_gains_are_unit_mean_with_rician_and_rayleigh_variance():
    gains = rician_power_gains(np.array([True, False]), 9.0, 200_000, np.random.default_rng(0)).astype(float)
    k = 10 ** 0.9
    assert gains.mean(axis=1) == pytest.approx([1.0, 1.0], abs=0.01)
    assert gains[0].var() == pytest.approx((1 + 2 * k) / (1 + k) ** 2, rel=0.03)
    assert gains[1].var() == pytest.approx(1.0, rel=0.03)
    assert gains.min() >= 0.0


def test_fading_blocks_draw_each_step_once_and_independently():
    steps, link_shape, n_prb = 70, (1, 3, 10, 3), 25
    blocks = FadingBlocks(link_shape, steps, 9.0, n_prb, max_steps=32)
    rng = np.random.default_rng(0)
    los = rng.random(link_shape) < 0.5
    gains = np.stack([blocks.gains(los, rng).copy() for _ in range(steps + 1)])
    assert blocks.drawn == steps + 1  # blocks of 32, 32 and 7: nothing drawn past the episode
    assert gains.shape == (steps + 1, *link_shape, n_prb) and gains.dtype == np.float32
    flat = gains.reshape(steps + 1, -1).astype(float)
    assert len({row.tobytes() for row in flat}) == steps + 1  # every step has fresh gains
    lag_one = np.corrcoef(flat[:-1].ravel(), flat[1:].ravel())[0, 1]
    assert abs(lag_one) < 0.01  # consecutive steps, also across block edges, are independent
    rayleigh = gains[..., ~los, :].astype(float)
    assert rayleigh.mean() == pytest.approx(1.0, abs=0.02) and rayleigh.var() == pytest.approx(1.0, rel=0.05)
    k = 10 ** 0.9
    rician = gains[..., los, :].astype(float)
    assert rician.mean() == pytest.approx(1.0, abs=0.02)
    assert rician.var() == pytest.approx((1 + 2 * k) / (1 + k) ** 2, rel=0.05)


def test_fading_blocks_follow_the_seed_and_start_afresh_at_reset():
    def episode(blocks, seed):
        rng, los = np.random.default_rng(seed), np.ones((1, 3, 10, 3), dtype=bool)
        blocks.reset()
        return np.stack([blocks.gains(los, rng).copy() for _ in range(9)])

    blocks = FadingBlocks((1, 3, 10, 3), 8, 9.0, 25, max_steps=4)
    first = episode(blocks, 0)
    np.testing.assert_array_equal(episode(blocks, 0), first)
    assert not np.array_equal(episode(blocks, 1), first)


def test_trace_sampler_matches_iid_statistics():
    def sinr_samples(sampler):
        cfg = make_config(wind="none", channel__fading_sampler=sampler, channel__shadowing=False)
        world = World(cfg, batch_size=16)
        out = []
        step = world.reset(seed=1, uav_positions=np.array(cfg.hotspots.centres))
        for _ in range(60):
            out.append(step.ue_sinr_db)
            step = world.step(np.zeros((16, 3, 2)) - [0, 1])
        return np.concatenate(out).ravel()

    iid, trace = sinr_samples("iid"), sinr_samples("trace")
    assert np.mean(trace) == pytest.approx(np.mean(iid), abs=0.3)
    assert np.std(trace) == pytest.approx(np.std(iid), rel=0.1)


def test_metrics_helpers():
    equal = np.full((1, 3, 10), 2.0)
    assert jain_index(equal)[0] == pytest.approx(1.0)
    one = np.zeros((1, 3, 10))
    one[0, 0, 0] = 5.0
    assert jain_index(one)[0] == pytest.approx(1 / 30)
    assert jain_index(np.zeros((1, 3, 10)))[0] == 1.0
    rates = np.arange(1.0, 31.0).reshape(1, 3, 10)
    assert rate_percentile(rates, 50)[0] == pytest.approx(15.5)
    assert rate_percentile(rates, 5)[0] == pytest.approx(np.percentile(np.arange(1.0, 31.0), 5))
    sinr = np.full((1, 3, 10), 0.0)
    sinr[0, 0, :5] = -10.0
    assert service_availability(rates, sinr, 3.0, -5.0)[0] == pytest.approx((30 - 5) / 30)


def hover_episode_r_fair(cfg, seed):
    world = World(cfg)
    step = world.reset(seed=seed, uav_positions=np.array(cfg.hotspots.centres))
    values = []
    while not step.truncated:
        moves = world.tracks[world.t + 1][None] - step.uav_position - world.wind[world.t][:, None, :]
        step = world.step(move_to_action(moves, cfg.uavs.r_max))
        values.append(step.r_fair[0])
    return float(np.mean(values))


def test_paper_operating_point_hover_over_hotspots():
    cfg = make_config(wind="none")
    values = [hover_episode_r_fair(cfg, seed) for seed in range(4)]
    assert all(20.0 <= v <= 24.0 for v in values), values
    reward = 1 / (1 + math.exp(-0.25 * (np.mean(values) - 20)))
    assert 0.55 <= reward <= 0.7


def test_random_placement_is_far_worse():
    cfg = make_config(wind="none")
    world = World(cfg, batch_size=32)
    step = world.reset(seed=5)
    assert step.r_fair.mean() < 0.0
    assert np.median(step.r_fair) < hover_episode_r_fair(cfg, 0) - 15.0
