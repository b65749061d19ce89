"""How much of an evaluation episode each trained policy keeps its UAVs on the area's edge.

A trained policy may park a UAV against the area's boundary (the World clips positions onto it),
where it stays whatever the wind does across the boundary, at the price of distance to its
hotspot. For every finished trial of the given studies (or run directories) this rolls out the
final model on eval-a and eval-b (the trainer's evaluation episodes and seed) and prints, per
trial, the mean R_fair (the episode average and on station) and the share of steps from
`--from-step` on that its UAVs spend on the edge (`uav_marl.analysis.at_edge`). Two references
come first: hover_oracle, and what parking costs, hover_oracle with the `--parked` UAVs held on
the long edge nearest their hotspots (y = y_min or y_max), keeping pace with them along x.

Run:  python examples/edge_share.py ~/studies/comparison [more studies or run dirs] [--from-step 64]
      [--episodes 10] [--parked 0,2]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from uav_marl.analysis import at_edge
from uav_marl.config import EVAL_SCENARIOS
from uav_marl.controllers import HoverOracle, make_controller
from uav_marl.core import WorldStep
from uav_marl.evaluation import run_episodes
from uav_marl.tables import markdown_table
from uav_marl.train.config import load_train_config
from uav_marl.train.policy import load_policy
from uav_marl.train.rundir import RunDir


def finished_runs(paths: list[Path]) -> list[Path]:
    """The finished run directories among `paths`, each a run or a study (its trials/*/seed_*)."""
    runs = []
    for path in paths:
        candidates = sorted(path.glob("trials/*/seed_*")) if (path / "trials").is_dir() else [path]
        runs += [run for run in candidates if RunDir(run).finished()]
    return runs


class ParkedHover(HoverOracle):
    """hover_oracle, but the `parked` UAVs fly to the long edge beside their hotspots: the same x,
    y on the boundary on their hotspot's side (the World clips a UAV there)."""

    def __init__(self, config, parked: tuple[int, ...]) -> None:
        super().__init__(config)
        self.parked = list(parked)

    def target_moves(self, step: WorldStep) -> np.ndarray:
        upcoming = self.world.upcoming(step.t)
        goal = upcoming.hotspot_centre.copy()
        world = self.config.world
        goal[:, self.parked, 1] = np.where(goal[:, self.parked, 1] < 0, world.y_min, world.y_max)
        return self.world.kinematics.move_for(goal - step.uav_position, upcoming.wind)


def edge_row(label: str, policy, config, episodes: int, from_step: int) -> dict:
    """Mean R_fair (episode average, on station) and the share of steps on the edge per UAV (D
    columns), per scenario."""
    row = {"trial": label}
    for scenario in EVAL_SCENARIOS:
        rows, trajectories = run_episodes(policy, config, scenario, episodes, record=True)
        edge = np.mean([at_edge(t.uav_position[from_step:], config) for t in trajectories], axis=(0, 1))
        row[f"{scenario} R_fair"] = float(np.mean([r["r_fair"] for r in rows]))
        on_station = [r["r_fair_on_station"] for r in rows if np.isfinite(r["r_fair_on_station"])]
        row[f"{scenario} on station"] = float(np.mean(on_station)) if on_station else math.nan  # never on station
        row[f"{scenario} on edge per UAV"] = " / ".join(f"{share:.0%}" for share in edge)
    return row


def uav_list(text: str) -> tuple[int, ...]:
    """`--parked`'s comma-separated UAV indices."""
    try:
        return tuple(sorted({int(part) for part in text.split(",")}))
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: UAV indices separated by commas, e.g. 0,2") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="study directories or run directories")
    parser.add_argument("--from-step", type=int, default=64, help="count steps from this one (after the fly-in)")
    parser.add_argument("--episodes", type=int, help="episodes per scenario (default: the trainer's evaluation's)")
    parser.add_argument("--parked", type=uav_list, default=(0, 2),
                        help="the UAVs the parking reference holds on the edge (default: 0,2)")
    args = parser.parse_args()
    runs = finished_runs(args.paths)
    if not runs:
        parser.error("no finished run among the given paths")
    train_config = load_train_config(runs[0] / "config.yaml")
    config = train_config.env
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes: got {args.episodes}; allowed: 1 or more")
    episodes = args.episodes or train_config.run.eval_episodes
    if not all(0 <= d < config.n_uavs for d in args.parked):
        parser.error(f"--parked: got {args.parked}; allowed: UAV indices from 0 to {config.n_uavs - 1}")
    parked = f"hover_oracle, UAV{'s' if len(args.parked) > 1 else ''} {' and '.join(map(str, args.parked))} parked"
    rows = [edge_row("hover_oracle", make_controller("hover_oracle", config), config, episodes, args.from_step),
            edge_row(parked, ParkedHover(config, args.parked), config, episodes, args.from_step)]
    for run in runs:
        run_config = load_train_config(run / "config.yaml")
        in_study = run.parent.parent.name == "trials"
        label = f"{run.parents[2].name}: {run.parent.name}/{run.name}" if in_study else run.name
        rows.append(edge_row(label, load_policy(run), run_config.env, episodes, args.from_step))
    print(markdown_table(rows))


if __name__ == "__main__":
    main()
