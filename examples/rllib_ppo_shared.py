"""One parameter-shared PPO run with RLlib on the PettingZoo env: sampling spread over Ray.

RLlib is the second client of the simulator (the study engine, `uav-marl study`, is the first):
use it for one large MARL run whose sampling should be distributed over many workers or
nodes; use the study engine for many seeded SB3 runs. The env is `uav_marl.parallel_env`
unchanged, wrapped by RLlib's own `ParallelPettingZooEnv`; every UAV maps to one shared policy.

Run:  python examples/rllib_ppo_shared.py --iterations 20 --env-runners 2 [--address HEAD:6379]
Needs the rllib extra: pip install 'uav-marl[rllib]'.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import uav_marl

ENV_NAME = "uav_marl_parallel"


def make_env(env_config: dict[str, Any]) -> ParallelPettingZooEnv:
    """The PettingZoo ParallelEnv with `env_config` as its config overrides, for RLlib."""
    return ParallelPettingZooEnv(uav_marl.parallel_env(**env_config))


def ppo_config(env_config: dict[str, Any], env_runners: int = 0, batch: int = 768, seed: int = 0) -> PPOConfig:
    """Shared-policy PPO with the paper's network (3 x 256) and learning rate."""
    register_env(ENV_NAME, make_env)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=env_runners, rollout_fragment_length="auto")
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kwargs: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            "shared": RLModuleSpec(model_config={"fcnet_hiddens": [256, 256, 256]})}))
        .training(lr=3e-5, gamma=0.99, lambda_=0.95, clip_param=0.2, train_batch_size_per_learner=batch,
                  minibatch_size=min(256, batch), num_epochs=2)
        .debugging(seed=seed)
    )


def train(iterations: int = 2, env_runners: int = 0, batch: int = 768, episode_steps: int = 64,
          address: str | None = None) -> list[dict[str, Any]]:
    """Train `iterations` RLlib iterations; returns one summary per iteration."""
    ray.init(address=address or "local", include_dashboard=False, log_to_driver=False,
             **({} if address else {"num_cpus": max(1, env_runners + 1)}))
    try:
        algo = ppo_config({"max_cycles": episode_steps}, env_runners, batch).build_algo()
        summaries = []
        for _ in range(iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            summaries.append({"iteration": int(result["training_iteration"]),
                              "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
                              "episode_return_mean": float(runners.get("episode_return_mean", float("nan"))),
                              "seconds": float(result.get("time_this_iter_s", float("nan")))})
        algo.stop()
        return summaries
    finally:
        ray.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--env-runners", type=int, default=0, help="sampling workers (0: sample in the driver)")
    parser.add_argument("--batch", type=int, default=768, help="agent steps per training iteration")
    parser.add_argument("--episode-steps", type=int, default=256)
    parser.add_argument("--address", default=None, help="join this Ray cluster instead of a local Ray")
    args = parser.parse_args()
    for summary in train(args.iterations, args.env_runners, args.batch, args.episode_steps, args.address):
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
