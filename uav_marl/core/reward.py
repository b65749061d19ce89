"""Rewards from the step's radio metrics (paper eq. 13, SPEC section 5)."""

from __future__ import annotations

import numpy as np

from uav_marl.config import RewardConfig


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function, written with tanh so that it never overflows."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def rewards(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
            sum_rate_mbps: np.ndarray) -> np.ndarray:
    """Per-agent rewards (B, D).

    Args:
        config: reward settings.
        r_fair: R_fair per world (B,).
        fair_share: each UAV's part of R_fair (B, D).
        sum_rate_mbps: sum throughput per world (B,).

    'sigmoid' (the paper): 1 / (1 + exp(-c_s (R_fair - c_m))) to every agent; 'r_fair' and
    'sum_rate': the raw team metric; 'local': sigmoid(c_s (D * share_d - c_m)), the team
    reward agent d would get if every UAV served its hotspot as well as d does.
    """
    n_uavs = fair_share.shape[-1]
    if config.kind == "local":
        return sigmoid(config.slope * (n_uavs * fair_share - config.midpoint))
    if config.kind == "sigmoid":
        team = sigmoid(config.slope * (r_fair - config.midpoint))
    elif config.kind == "r_fair":
        team = r_fair
    else:
        team = sum_rate_mbps
    out = np.empty(fair_share.shape)  # a broadcast copy: cheaper than np.repeat on small arrays
    out[...] = team[:, None]
    return out
