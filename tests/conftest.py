"""Shared fixtures: the config combinations every face is tested over."""

from __future__ import annotations

import os

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

COMBOS = {
    "paper": {},
    "no-wind": {"wind": "none"},
    "gust-uma_av": {"wind": "gust", "channel__model": "uma_av"},
    "turbulence-dead_reckoning-1uav": {"wind": "turbulence", "observation__position_source": "dead_reckoning",
                                       "n_uavs": 1},
    "shear-expected-trace-2uav": {"wind": "shear", "n_uavs": 2, "channel__los": "expected",
                                  "channel__fading_sampler": "trace"},
    "constant-noise-id-drag-4uav": {"wind": "constant", "n_uavs": 4, "observation__aoa_noise_deg": 5.0,
                                    "observation__agent_id": True, "uavs__wind_coupling": "drag"},
}
"""Wind presets x both channel models x both position sources x 1-4 UAVs (and the options)."""


@pytest.fixture(params=list(COMBOS), ids=list(COMBOS))
def combo(request) -> dict:
    """One config combination as keyword overrides."""
    return dict(COMBOS[request.param])


class Crash(Exception):
    """Stands for a process dying at the point a test plants it (what it wrote stays)."""


def crash_after_first_checkpoint(monkeypatch, start):
    """Call `start()` (a training run) with the trainer dying right after its first checkpoint."""
    from uav_marl.train.runner import Trainer

    original = Trainer.checkpoint

    def checkpoint_then_die(self, *args):
        original(self, *args)
        raise Crash

    monkeypatch.setattr(Trainer, "checkpoint", checkpoint_then_die)
    with pytest.raises(Crash):
        start()
    monkeypatch.setattr(Trainer, "checkpoint", original)
