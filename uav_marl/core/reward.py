"""Rewards from the step's radio metrics (paper eq. 13, SPEC section 5).

The reward kinds live in `REWARD_KINDS` by the name of ``reward.kind``; `team_reward` is the
one definition of the team reward (the mean over agents) that every face and metric uses.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uav_marl.config import Registry, RewardConfig
from uav_marl.core.arrays import axis_mean

RewardKind = Callable[[RewardConfig, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""(config, r_fair (B,), fair_share (B, D), sum_rate_mbps (B,)) -> per-agent rewards (B, D)."""

REWARD_KINDS: Registry[RewardKind] = Registry("reward.kind")
"""Reward kinds by the name of ``reward.kind``."""


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function, written with tanh so that it never overflows."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def to_every_agent(team: np.ndarray, n_agents: int) -> np.ndarray:
    """A team value per world (B,) given to each of `n_agents` agents, (B, D)."""
    out = np.empty((team.shape[0], n_agents))  # a broadcast copy: cheaper than np.repeat on small arrays
    out[...] = team[:, None]
    return out


def team_reward(per_agent: np.ndarray) -> np.ndarray:
    """The team reward: the mean over agents (last axis) of per-agent rewards (..., D)."""
    return axis_mean(per_agent, -1)


@REWARD_KINDS.register("sigmoid")
def sigmoid_reward(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
                   sum_rate_mbps: np.ndarray) -> np.ndarray:
    """The paper's 1 / (1 + exp(-c_s (R_fair - c_m))) to every agent."""
    return to_every_agent(sigmoid(config.slope * (r_fair - config.midpoint)), fair_share.shape[-1])


@REWARD_KINDS.register("r_fair")
def r_fair_reward(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
                  sum_rate_mbps: np.ndarray) -> np.ndarray:
    """Raw R_fair to every agent."""
    return to_every_agent(r_fair, fair_share.shape[-1])


@REWARD_KINDS.register("sum_rate")
def sum_rate_reward(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
                    sum_rate_mbps: np.ndarray) -> np.ndarray:
    """Sum throughput (Mbps) to every agent."""
    return to_every_agent(sum_rate_mbps, fair_share.shape[-1])


@REWARD_KINDS.register("local")
def local_reward(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
                 sum_rate_mbps: np.ndarray) -> np.ndarray:
    """sigmoid(c_s (D share_d - c_m)): the team reward agent d would get if every UAV served its
    hotspot as well as d does."""
    return sigmoid(config.slope * (fair_share.shape[-1] * fair_share - config.midpoint))


def rewards(config: RewardConfig, r_fair: np.ndarray, fair_share: np.ndarray,
            sum_rate_mbps: np.ndarray) -> np.ndarray:
    """Per-agent rewards (B, D) of the kind ``config.kind`` (see `REWARD_KINDS`).

    Args:
        config: reward settings.
        r_fair: R_fair per world (B,).
        fair_share: each UAV's part of R_fair (B, D).
        sum_rate_mbps: sum throughput per world (B,).
    """
    return REWARD_KINDS[config.kind](config, r_fair, fair_share, sum_rate_mbps)
