"""The TorchRL face: specs TorchRL accepts, and the physics of B ParallelEnvs (seeding='per_world') or
of one batched World (seeding='batch') through rollouts that cross episode ends (TorchRL's own reset of
finished worlds)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs the torchrl extra: pip install -c constraints.txt -e '.[torchrl]'")

import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uav_marl import parallel_env
from uav_marl.bench.torchrl_env import run_torchrl_env
from uav_marl.bench.writer import markers
from uav_marl.config import make_config
from uav_marl.core import World
from uav_marl.torchrl import GROUP, UAVTorchRLEnv

STEPS = 4
"""Episode length in these tests: a rollout of 2.5 episodes crosses two episode ends."""


class Replay:
    """A policy that plays pre-drawn actions (T, B, D, 2), one set per call."""

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions, self.t = actions, 0

    def __call__(self, td: TensorDict) -> TensorDict:
        td.set((GROUP, "action"), self.actions[self.t])
        self.t += 1
        return td


def drawn_actions(steps: int, worlds: int, uavs: int = 3) -> torch.Tensor:
    generator = torch.Generator().manual_seed(7)
    return torch.rand(steps, worlds, uavs, 2, generator=generator) * 2.4 - 1.2  # some beyond [-1, 1]: clipped


@pytest.mark.parametrize("seeding", ["batch", "per_world"])
def test_specs_pass_torchrl_checks_and_hold_every_step(seeding):
    env = UAVTorchRLEnv(num_worlds=3, seeding=seeding, seed=1, max_cycles=STEPS)
    check_env_specs(env)
    assert env.batch_size == torch.Size([3]) and env.group_map == {GROUP: ["uav_0", "uav_1", "uav_2"]}
    assert env.full_observation_spec[GROUP, "observation"].shape == (3, 3, 12)
    assert env.full_observation_spec["state"].shape == (3, 8 * 3 + 3)
    assert env.full_action_spec[GROUP, "action"].shape == (3, 3, 2)
    assert env.full_reward_spec[GROUP, "reward"].shape == (3, 3, 1)
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (3, 1) and env.full_done_spec[GROUP, key].shape == (3, 3, 1)
    rollout = env.rollout(3 * STEPS, break_when_any_done=False)
    keys = env.full_observation_spec.keys(True, True)
    assert all(env.full_observation_spec.is_in(rollout["next"][:, t].select(*keys)) for t in range(3 * STEPS))
    done = rollout["next", "done"].squeeze(-1)
    assert done[:, STEPS - 1::STEPS].all() and done.sum() == 3 * 3
    assert not rollout["next", "terminated"].any()
    assert torch.equal(rollout["next", GROUP, "truncated"].all(-2), rollout["next", "truncated"])


def test_per_world_rollout_is_b_parallel_envs_with_consecutive_seeds():
    worlds, steps, seed = 3, int(2.5 * STEPS), 11
    actions = drawn_actions(steps, worlds)
    env = UAVTorchRLEnv(num_worlds=worlds, seeding="per_world", seed=seed, max_cycles=STEPS)
    rollout = env.rollout(steps, policy=Replay(actions), break_when_any_done=False)
    for b in range(worlds):
        pz = parallel_env(max_cycles=STEPS)
        observations, _ = pz.reset(seed=seed + b)
        for t in range(steps):
            assert np.array_equal(rollout[GROUP, "observation"][b, t].numpy(), np.stack(list(observations.values())))
            assert np.array_equal(rollout["state"][b, t].numpy(), pz.state())
            observations, rewards, _, truncations, _ = pz.step(
                {a: actions[t, b, d].numpy() for d, a in enumerate(pz.possible_agents)})
            assert np.array_equal(rollout["next", GROUP, "observation"][b, t].numpy(),
                                  np.stack(list(observations.values())))
            assert np.array_equal(rollout["next", GROUP, "reward"][b, t, :, 0].numpy(),
                                  np.float32(list(rewards.values())))
            assert np.array_equal(rollout["next", "state"][b, t].numpy(), pz.state())
            assert bool(rollout["next", "truncated"][b, t]) == all(truncations.values())
            if all(truncations.values()):
                observations, _ = pz.reset()  # no seed: the generators go on, as the env's reset does


def test_batch_rollout_is_one_world_of_b_and_one_world_the_parallel_env():
    worlds, steps, seed = 4, int(2.5 * STEPS), 5
    actions = drawn_actions(steps, worlds)
    env = UAVTorchRLEnv(num_worlds=worlds, seed=seed, max_cycles=STEPS)
    rollout = env.rollout(steps, policy=Replay(actions), break_when_any_done=False)
    world = World(make_config(max_cycles=STEPS), batch_size=worlds)
    step = world.reset(seed=seed)
    for t in range(steps):
        assert np.array_equal(rollout[GROUP, "observation"][:, t].numpy(), step.observation)
        step = world.step(actions[t].numpy())
        assert np.array_equal(rollout["next", GROUP, "observation"][:, t].numpy(), step.observation)
        assert np.array_equal(rollout["next", GROUP, "reward"][:, t, :, 0].numpy(), step.reward.astype(np.float32))
        assert np.array_equal(rollout["next", "state"][:, t].numpy(), world.state(step))
        assert np.array_equal(rollout["next", GROUP, "info", "r_fair"][:, t, 0].numpy(), step.r_fair.astype(np.float32))
        if step.truncated:
            step = world.reset()
    single = UAVTorchRLEnv(seed=seed, max_cycles=STEPS).rollout(steps, policy=Replay(actions[:, :1]),
                                                                break_when_any_done=False)
    pz = parallel_env(max_cycles=STEPS)
    pz.reset(seed=seed)
    for t in range(STEPS):
        observations, rewards, *_ = pz.step({a: actions[t, 0, d].numpy() for d, a in enumerate(pz.possible_agents)})
        assert np.array_equal(single["next", GROUP, "observation"][0, t].numpy(), np.stack(list(observations.values())))
        assert np.array_equal(single["next", GROUP, "reward"][0, t, :, 0].numpy(), np.float32(list(rewards.values())))


def test_seeds_reproduce_and_worlds_differ():
    def first_observations(seed, seeding):
        return UAVTorchRLEnv(num_worlds=3, seeding=seeding, seed=seed).reset()[GROUP, "observation"]

    for seeding in ("batch", "per_world"):
        a, b = first_observations(3, seeding), first_observations(3, seeding)
        assert torch.equal(a, b) and not torch.equal(a, first_observations(4, seeding))
        assert not torch.equal(a[0], a[1]) and not torch.equal(a[1], a[2])  # no copies replaying one episode


@pytest.mark.parametrize("seeding", ["batch", "per_world"])
def test_a_reset_of_some_worlds_is_refused_and_of_all_accepted(seeding):
    env = UAVTorchRLEnv(num_worlds=3, seeding=seeding, seed=0, max_cycles=STEPS)
    td = env.reset()
    td.set((GROUP, "action"), torch.zeros(3, 3, 2))
    td = env.step(td)["next"]
    with pytest.raises(ValueError, match=r"_reset: got a reset of worlds \[1\] of 3; the worlds run in lockstep"):
        env.reset(td.clone().set("_reset", torch.tensor([[False], [True], [False]])))  # as maybe_reset passes it
    reset = env.reset(td.set("_reset", torch.ones(3, 1, dtype=torch.bool)))
    assert env.worlds.world.t == 0 and torch.equal(reset["state"][:, -1], torch.zeros(3))


def test_device_holds_every_tensor_and_bad_arguments_are_refused():
    env = UAVTorchRLEnv(num_worlds=2, device=torch.device("cpu"), max_cycles=STEPS)
    rollout = env.rollout(2)
    assert all(value.device == env.device for value in rollout.values(True, True))
    with pytest.raises(ValueError, match="seeding: got 'shared'; allowed: 'batch', 'per_world'"):
        UAVTorchRLEnv(seeding="shared")
    with pytest.raises(ValueError, match="num_worlds: got 0; allowed: an integer >= 1"):
        UAVTorchRLEnv(num_worlds=0)
    with pytest.raises(ValueError, match="seed: got -1"):
        env.set_seed(-1)


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
def test_benchmark_writes_its_block_only(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    out.write_text("# Benchmarks\n\nhand-written notes\n")
    body = run_torchrl_env(out, num_worlds=2, repeats=1, min_seconds=0.01)
    text = out.read_text()
    start, end = markers("torchrl-env")
    assert text.startswith("# Benchmarks\n\nhand-written notes\n") and f"{start}\n{body}\n{end}" in text
    assert "| env | worlds per call | env steps/s | x wrapper |" in body
    assert "| UAVTorchRLEnv(num_worlds=2, seeding='per_world') | 2 |" in body
