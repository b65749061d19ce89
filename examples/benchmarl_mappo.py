"""MAPPO with BenchMARL on the UAV-BS task: a few thousand frames on the CPU.

The task (`uav_marl.benchmarl`) runs BenchMARL's environment copies as the worlds of one batched
TorchRL env, and MAPPO's centralized critic reads the global state (true UAV and hotspot positions
and velocities, the wind, the time) while each actor sees its own UAV's observation. Each
iteration collects one episode in every world, then trains on it; the run evaluates at its end on
`--eval-episodes` worlds and writes BenchMARL's CSV logs under `--out`.

Run:  python examples/benchmarl_mappo.py --frames 4096 --worlds 4 [--wind gust --channel uma_av --gps-denied]
Needs the marl extra (make installs it; by hand: pip install -c constraints.txt -e '.[marl]', then
pip install --no-deps -c constraints.txt benchmarl).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path
from typing import Any

from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDictBase

from uav_marl.benchmarl import BENCHMARL_ALGORITHMS, algorithm_config, uav_task
from uav_marl.torchrl import GROUP


class EvaluationSummary(Callback):
    """Keeps the last evaluation's episodes: each world's episode return (team mean) and mean R_fair."""

    def __init__(self) -> None:
        super().__init__()
        self.returns: list[float] = []
        self.r_fair: list[float] = []

    def on_evaluation_end(self, rollouts: list[TensorDictBase]) -> None:
        self.returns = [float(r["next", GROUP, "reward"].sum(0).mean()) for r in rollouts]
        self.r_fair = [float(r["next", GROUP, "info", "r_fair"].mean()) for r in rollouts]


def make_experiment(frames: int, worlds: int, out: str | Path, episode_steps: int = 256, seed: int = 0,
                    eval_episodes: int = 2, algo: str = "mappo", callbacks: list[Callback] | None = None,
                    **task: Any) -> Experiment:
    """A BenchMARL experiment of `algo` on `uav_task(**task)`: iterations of one episode per world
    (`frames` rounded up to whole iterations), 4 minibatch iterations each, one evaluation at the end."""
    Path(out).mkdir(parents=True, exist_ok=True)  # BenchMARL puts its run folder inside
    batch = worlds * episode_steps
    iterations = max(1, math.ceil(frames / batch))
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.max_n_frames = iterations * batch
    config.on_policy_collected_frames_per_batch = config.off_policy_collected_frames_per_batch = batch
    config.on_policy_n_envs_per_worker = config.off_policy_n_envs_per_worker = worlds
    config.on_policy_n_minibatch_iters = 4
    config.on_policy_minibatch_size = min(256, batch)
    config.evaluation_interval = iterations * batch
    config.evaluation_episodes = eval_episodes
    config.loggers = ["csv"]
    config.create_json = True
    config.render = False
    config.checkpoint_interval = 0
    config.save_folder = str(out)
    return Experiment(task=uav_task(max_steps=episode_steps, **task), algorithm_config=algorithm_config(algo),
                      model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                      seed=seed, config=config, callbacks=callbacks)


def train(frames: int = 4096, worlds: int = 4, out: str | Path | None = None, **kwargs: Any) -> dict[str, Any]:
    """Run `make_experiment(frames, worlds, out, **kwargs)`; returns its frames, iterations and last evaluation."""
    summary = EvaluationSummary()
    out = Path(out or tempfile.mkdtemp(prefix="benchmarl_mappo_"))
    experiment = make_experiment(frames, worlds, out, callbacks=[summary], **kwargs)
    experiment.run()
    return {"frames": experiment.total_frames, "iterations": experiment.n_iters_performed,
            "eval_returns": summary.returns, "eval_r_fair": summary.r_fair, "folder": str(experiment.folder_name)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4096, help="frames to collect (world steps), rounded up")
    parser.add_argument("--worlds", type=int, default=4, help="worlds stepped together (BenchMARL's n_envs)")
    parser.add_argument("--episode-steps", type=int, default=256, help="episode.max_steps")
    parser.add_argument("--algo", default="mappo", choices=list(BENCHMARL_ALGORITHMS), help="a BenchMARL algorithm")
    parser.add_argument("--wind", default="paper", help="a wind preset: none, constant, shear, gust, turbulence, paper")
    parser.add_argument("--channel", default="uma", help="channel.model: uma or uma_av")
    parser.add_argument("--gps-denied", action="store_true", help="dead-reckoned positions in the observation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="BenchMARL's save folder (default: a new temp folder)")
    args = parser.parse_args(argv)
    print(json.dumps(train(args.frames, args.worlds, args.out, episode_steps=args.episode_steps, seed=args.seed,
                           algo=args.algo, wind=args.wind, channel=args.channel, gps_denied=args.gps_denied),
                     indent=2))


if __name__ == "__main__":
    main()
