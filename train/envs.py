"""The training VecEnv for a run, and its simulation state for exact checkpoints."""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from uav_marl.train.config import TrainConfig
from uav_marl.wrappers import BatchedVecEnv, CentralizedEnv, SuperSuitVecEnv, supersuit_vec_env


def make_vec_env(config: TrainConfig) -> VecMonitor:
    """The run's VecEnv (backend `run.vec_env`), under SB3's VecMonitor for episode statistics."""
    run, env = config.run, config.env
    if run.vec_env == "native":
        venv: VecEnv = BatchedVecEnv(env, num_worlds=run.num_worlds, layout=run.mode)
    elif run.vec_env == "supersuit":
        venv = supersuit_vec_env(env, num_worlds=run.num_worlds)
    else:
        venv = DummyVecEnv([lambda: CentralizedEnv(env) for _ in range(run.num_worlds)])
    return VecMonitor(venv)


def simulators(venv: VecEnv) -> list[Any]:
    """The objects holding simulation state inside `venv` (they have get/set_sim_state)."""
    inner = venv.venv if isinstance(venv, VecMonitor) else venv
    if isinstance(inner, BatchedVecEnv):
        return [inner]
    if isinstance(inner, SuperSuitVecEnv):
        return list(inner.parallel_envs)
    return [env.unwrapped.parallel for env in inner.envs]


def capture_env_state(venv: VecEnv) -> list[dict[str, Any]]:
    """Simulation state of every simulator in `venv` (worlds, generators, last steps: data and
    uav_marl objects, which `uav_marl.train.state_codec.encode_state` stores without pickle)."""
    return [sim.get_sim_state() for sim in simulators(venv)]


def restore_env_state(venv: VecEnv, states: list[dict[str, Any]]) -> None:
    """Put back what `capture_env_state` returned into a freshly built `venv`."""
    sims = simulators(venv)
    if len(sims) != len(states):
        raise ValueError(f"checkpoint holds {len(states)} simulators; this run's env has {len(sims)}")
    for sim, state in zip(sims, states, strict=True):
        sim.set_sim_state(state)
