"""Hotspots, UEs and UAV kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl.config import EnvConfig, make_config
from uav_marl.core.geometry import action_to_move, move_to_action, reflect
from uav_marl.core.mobility import UAVKinematics, hotspot_tracks, sample_ue_offsets


def test_hotspots_stay_in_the_area_and_reflect():
    cfg = EnvConfig()
    tracks = hotspot_tracks(cfg.hotspots, cfg.world, steps=2000)
    x = tracks[..., 0]
    assert x.min() >= -350.0 - 1e-9 and x.max() <= 350.0 + 1e-9
    np.testing.assert_allclose(tracks[..., 1], np.broadcast_to([-550.0, 0.0, 550.0], x.shape), atol=1e-9)
    vx = np.diff(x, axis=0)
    assert np.allclose(np.abs(vx[np.abs(vx) > 1e-9]).max(), 10.0)
    # hotspot 1 starts at x = 350 moving right-to-left and turns at x = -350 after 70 steps
    assert x[1, 1] == pytest.approx(340.0) and x[70, 1] == pytest.approx(-350.0) and x[71, 1] == pytest.approx(-340.0)
    # hotspot 0 starts on the west edge of its range: it moves west and turns at once
    assert x[1, 0] == pytest.approx(-340.0)
    assert (np.sign(vx[:, 1])[:-1] != np.sign(vx[:, 1])[1:]).sum() >= 20  # many reflections


def test_reflect_folds_any_overshoot():
    low, high = np.array([0.0]), np.array([10.0])
    positions = np.array([[-3.0], [13.0], [27.0], [-25.0], [10.0]])
    np.testing.assert_allclose(reflect(positions, low, high).ravel(), [3.0, 7.0, 7.0, 5.0, 10.0])


def test_fast_hotspots_never_escape():
    cfg = make_config(hotspots__speed=100.0, hotspots__heading_deg=37.0, world__dt=3.0)
    tracks = hotspot_tracks(cfg.hotspots, cfg.world, steps=500)
    assert (tracks[..., 0] >= -350 - 1e-9).all() and (tracks[..., 0] <= 350 + 1e-9).all()
    assert (tracks[..., 1] >= -550 - 1e-9).all() and (tracks[..., 1] <= 550 + 1e-9).all()


def test_ue_offsets_lie_in_the_disc():
    offsets = sample_ue_offsets(EnvConfig(), batch=50, rng=np.random.default_rng(0))
    assert offsets.shape == (50, 3, 10, 2)
    r = np.hypot(offsets[..., 0], offsets[..., 1])
    assert r.max() <= 50.0
    # uniform in area: the share inside half the radius is about a quarter
    assert (r < 25.0).mean() == pytest.approx(0.25, abs=0.03)


def test_action_mapping_and_its_inverse():
    moves = action_to_move(np.array([[0.0, 1.0], [0.5, -1.0], [1.0, 0.0], [-0.5, 0.0], [3.0, 9.0]]), r_max=20.0)
    np.testing.assert_allclose(moves, [[20.0, 0.0], [0.0, 0.0], [-10.0, 0.0], [0.0, -10.0], [-20.0, 0.0]],
                               atol=1e-12)
    target = np.array([[3.0, -4.0], [-12.0, 5.0]])
    np.testing.assert_allclose(action_to_move(move_to_action(target, 20.0), 20.0), target, atol=1e-12)
    np.testing.assert_allclose(action_to_move(move_to_action(np.array([[60.0, 0.0]]), 20.0), 20.0), [[20.0, 0.0]])


def test_disc_action_mapping_reaches_full_speed_on_the_edge_and_inverts():
    edge = np.array([[1.0, 0.3], [1.0, -1.0], [-0.2, 1.0], [0.0, -1.0]])
    moves = action_to_move(edge, 20.0, "disc")
    np.testing.assert_allclose(np.hypot(moves[:, 0], moves[:, 1]), 20.0)  # the square's edge is full speed
    np.testing.assert_allclose(action_to_move(np.array([[0.5, 0.0], [0.0, 0.0]]), 20.0, "disc"), [[10.0, 0.0], [0, 0]])
    headings = np.degrees(np.arctan2(*action_to_move(np.stack((np.ones(9), np.linspace(-1, 1, 9)), -1), 20.0,
                                                     "disc").T[::-1]))
    assert np.all(np.diff(headings) > 0) and headings[0] == pytest.approx(-45) and headings[-1] == pytest.approx(45)
    actions = np.random.default_rng(0).uniform(-1, 1, (1000, 2))
    np.testing.assert_allclose(move_to_action(action_to_move(actions, 20.0, "disc"), 20.0, "disc"), actions,
                               atol=1e-9)
    np.testing.assert_allclose(action_to_move(move_to_action(np.array([[0.0, -60.0]]), 20.0, "disc"), 20.0, "disc"),
                               [[0.0, -20.0]], atol=1e-9)


def test_kinematic_coupling_adds_wind_and_clips():
    cfg = EnvConfig()
    kin = UAVKinematics(cfg.uavs, cfg.world)
    pos = np.array([[[0.0, 0.0], [395.0, 0.0]]])
    moves = np.array([[[10.0, 0.0], [10.0, 0.0]]])
    wind = np.array([[1.0, -2.0]])
    np.testing.assert_allclose(kin.step(pos, moves, wind), [[[11.0, -2.0], [400.0, -2.0]]])


def test_drag_coupling_relaxes_to_command_plus_wind():
    cfg = make_config(uavs__wind_coupling="drag", uavs__initial_speed=0.0)
    kin = UAVKinematics(cfg.uavs, cfg.world)
    kin.reset(1, 1, np.random.default_rng(0))
    pos = np.zeros((1, 1, 2))
    for _ in range(60):
        pos = kin.step(pos, np.array([[[2.0, 0.0]]]), np.array([[0.0, 1.0]]))
    np.testing.assert_allclose(kin.velocity, [[[2.0, 1.0]]], atol=1e-6)
    assert pos[0, 0, 0] < 120.0  # it lagged behind the kinematic 60 x 2 m at the start
