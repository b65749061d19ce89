"""Per-UAV analysis of evaluation episodes: tables (pandas) and figures (matplotlib).

Used by ``notebooks/per_uav_analysis.ipynb``; every number the notebook states comes from
these functions applied to recorded `Trajectory` objects.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uav_marl.config import EnvConfig
from uav_marl.core import ACTION_MAPPINGS
from uav_marl.core.geometry import area_bounds, norm2d
from uav_marl.evaluation_dir import Trajectory
from uav_marl.render import colour


def gust_window(config: EnvConfig) -> tuple[int, int]:
    """Rows [t0 + 1, t0 + T_g + 1] of `per_step` under the gust (row t holds the wind of the step
    into t, which is wind-profile index t - 1)."""
    return config.wind.gust_start + 1, config.wind.gust_start + config.wind.gust_duration + 1


def commanded_moves(trajectory: Trajectory, config: EnvConfig) -> np.ndarray:
    """The displacements (T, D, 2) the policy commanded, step by step.

    The World records them (`WorldStep.move`); a trajectory that carries them (a ``move`` of
    shape (T + 1, D, 2), zero at reset) is read as is. A trajectory without them (recorded
    before the World kept them) has only the actions, which are mapped with the config's action
    mapping, as the World did.
    """
    recorded = getattr(trajectory, "move", None)
    if recorded is not None:
        return np.asarray(recorded)[1:]
    return ACTION_MAPPINGS[config.uavs.action_mapping].move(trajectory.actions, config.uavs.r_max)


EDGE_TOLERANCE_M = 1.0
"""A UAV this close to the area's boundary is at its edge (the World clips positions onto it)."""


def at_edge(positions: np.ndarray, config: EnvConfig) -> np.ndarray:
    """Whether each position (..., 2) lies on the area's edge, within `EDGE_TOLERANCE_M`."""
    low, high = area_bounds(config.world, EDGE_TOLERANCE_M)
    return np.any((positions <= low) | (positions >= high), axis=-1)


def per_step(trajectory: Trajectory, config: EnvConfig) -> pd.DataFrame:
    """One row per (step, UAV): distance to its hotspot, its UEs' SINR and rate, AoA spread,
    wind speed, drift, the commanded heading and step length, and whether it is at the area's
    edge (a trained policy may park a UAV there: it stays on the boundary whatever the wind does across it)."""
    moves = commanded_moves(trajectory, config)  # (T, D, 2)
    steps, n_uavs = moves.shape[:2]
    distance = norm2d(trajectory.uav_position - trajectory.hotspot_centre)
    edge = at_edge(trajectory.uav_position, config)
    t = np.arange(1, steps + 1)
    frames = []
    for d in range(n_uavs):
        frames.append(pd.DataFrame({
            "t": t, "uav": d,
            "hotspot_distance_m": distance[1:, d],
            "sinr_db": trajectory.ue_sinr_db[1:, d].mean(axis=-1),
            "rate_mbps": trajectory.ue_rate_mbps[1:, d].mean(axis=-1),
            "rate_p5_mbps": np.percentile(trajectory.ue_rate_mbps[1:, d], 5, axis=-1),
            "aoa_spread": trajectory.aoa_spread[1:, d],
            "wind_mps": norm2d(trajectory.wind[1:]),
            "drift_m": trajectory.drift[1:, d],
            "heading_deg": np.degrees(np.arctan2(moves[:, d, 1], moves[:, d, 0])),
            "step_m": norm2d(moves[:, d]),
            "at_edge": edge[1:, d].astype(float),
        }))
    return pd.concat(frames, ignore_index=True)


def per_uav_summary(trajectories: Mapping[str, Trajectory], config: EnvConfig) -> pd.DataFrame:
    """Episode means per (policy, UAV)."""
    rows = []
    for name, trajectory in trajectories.items():
        frame = per_step(trajectory, config)
        for d, group in frame.groupby("uav"):
            rows.append({"policy": name, "uav": f"uav_{d}", **group.drop(columns=["t", "uav"]).mean().to_dict()})
    return pd.DataFrame(rows).round(3)


def gust_response(trajectories: Mapping[str, Trajectory], config: EnvConfig) -> pd.DataFrame:
    """Mean step length, drift and distance before, during and after the gust, per policy and UAV."""
    start, end = gust_window(config)
    rows = []
    for name, trajectory in trajectories.items():
        frame = per_step(trajectory, config)
        phase = np.select([frame["t"] < start, frame["t"] <= end, frame["t"] <= end + 20],
                          ["before", "during", "after (20 steps)"], default="later")
        frame = frame.assign(phase=phase)
        for (d, ph), group in frame[frame["t"] >= start - 20].groupby(["uav", "phase"], sort=False):
            rows.append({"policy": name, "uav": f"uav_{d}", "phase": ph, "step_m": group["step_m"].mean(),
                         "drift_m": group["drift_m"].mean(), "hotspot_distance_m": group["hotspot_distance_m"].mean()})
    columns = ["policy", "uav", "phase", "step_m", "drift_m", "hotspot_distance_m"]
    return pd.DataFrame(rows, columns=columns).round(2)


def trajectories_figure(trajectories: Mapping[str, Trajectory], config: EnvConfig) -> Figure:
    """One panel per UAV: each policy's path against that UAV's hotspot track."""
    n_uavs = next(iter(trajectories.values())).uav_position.shape[1]
    figure = Figure(figsize=(3.2 * n_uavs, 4.4))
    axes = np.atleast_1d(figure.subplots(1, n_uavs, squeeze=False)).ravel()
    world = config.world
    for d, ax in enumerate(axes):
        first = next(iter(trajectories.values()))
        ax.plot(first.hotspot_centre[:, d, 0], first.hotspot_centre[:, d, 1], color="black", lw=4, alpha=0.2,
                label="hotspot track")
        for i, (name, trajectory) in enumerate(trajectories.items()):
            ax.plot(trajectory.uav_position[:, d, 0], trajectory.uav_position[:, d, 1], color=colour(i), lw=1,
                    label=name)
        ax.set_xlim(world.x_min, world.x_max)
        ax.set_ylim(world.y_min, world.y_max)
        ax.set_aspect("equal")
        ax.set_title(f"uav_{d}", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=6, loc="lower right")
    figure.tight_layout()
    return figure


def time_series_figure(trajectories: Mapping[str, Trajectory], config: EnvConfig,
                       columns: tuple[str, ...] = ("hotspot_distance_m", "sinr_db", "rate_mbps")) -> Figure:
    """Rows: the chosen per-step quantities; columns: UAVs; one line per policy; gust shaded."""
    frames = {name: per_step(t, config) for name, t in trajectories.items()}
    n_uavs = int(next(iter(frames.values()))["uav"].max()) + 1
    figure = Figure(figsize=(3.4 * n_uavs, 2.2 * len(columns)))
    axes = figure.subplots(len(columns), n_uavs, sharex=True, squeeze=False)
    start, end = gust_window(config)
    for row, column in enumerate(columns):
        for d in range(n_uavs):
            ax = axes[row, d]
            ax.axvspan(start, end, color="grey", alpha=0.2, lw=0)
            for i, (name, frame) in enumerate(frames.items()):
                own = frame[frame["uav"] == d]
                ax.plot(own["t"], own[column], color=colour(i), lw=0.9, label=name)
            ax.set_title(f"uav_{d}: {column}", fontsize=8)
            ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("step (gust shaded)", fontsize=7)
    figure.tight_layout()
    return figure


def spread_vs_distance_figure(trajectories: Mapping[str, Trajectory], config: EnvConfig) -> Figure:
    """AoA spread 1 - R against the distance to the hotspot centre: what the AoA tells a UAV."""
    figure = Figure(figsize=(6, 4))
    ax = figure.subplots()
    for i, (name, trajectory) in enumerate(trajectories.items()):
        frame = per_step(trajectory, config)
        ax.scatter(frame["hotspot_distance_m"], frame["aoa_spread"], s=3, color=colour(i), alpha=0.5, label=name)
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("distance to hotspot centre (m)")
    ax.set_ylabel("AoA spread 1 - R")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    figure.tight_layout()
    return figure
