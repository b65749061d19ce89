"""BenchMARL's side of a training run (`BenchMARLLearner`) and of a trained model (`BenchMARLModel`).

A BenchMARL `Experiment` of the run's algorithm (`uav_marl.train.algorithms.benchmarl`) on the UAV
task over the run's whole env config (`uav_marl.benchmarl.UAVTask`), with BenchMARL's collector,
replay buffers, losses and optimizers. BenchMARL's own loop (``Experiment.run``) runs to the end of
its budget and closes the experiment, so the learner drives one iteration at a time as that loop
does (collect a batch, extend the group's buffer, the optimizer steps, the exploration annealing,
the collector's weights), and leaves out what the trainer does instead: BenchMARL's evaluation,
loggers and checkpoints are off. Its experiment folder (where BenchMARL pickles its configs, never
read here) is a temporary one.

Exactness of a resume: BenchMARL's own checkpoint (``Experiment.state_dict``) holds the losses'
parameters, the replay buffers, the collector's counters and the iteration counters, but not the
Adam states, the environments' generators or the global random states, so resuming from it alone
does not continue the run exactly. A checkpoint of this learner adds all three (the optimizers and
the policy in model.zip, the simulation state and the generators in state.json/state.npz), and
the collector's next batch continues the episode the checkpoint was taken in: a resumed run trains
exactly as an uninterrupted one (tests/test_benchmarl_runs.py).

``model.zip`` is a zip of ``info.json`` and torch files read with ``weights_only=True``: nothing in
it is unpickled. A checkpoint's holds ``experiment.pt`` and ``optimizers.pt`` beside the policy;
the final model only the policy (``policy.pt``).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import tempfile
import zipfile
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from benchmarl.utils import seed_everything
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from uav_marl.benchmarl import BENCHMARL_ALGORITHMS, UAVTask
from uav_marl.policy import Policy
from uav_marl.torchrl import GROUP, UAVTorchRLEnv
from uav_marl.train.algorithms import learn_cadence
from uav_marl.train.checkpoint import (
    global_random_state,
    global_random_state_kept,
    restore_global_random_state,
    write_checkpoint,
)
from uav_marl.train.config import TrainConfig
from uav_marl.train.policy import TrainedPolicy
from uav_marl.train.rundir import CheckpointDir, CheckpointError, RunDir

FORMAT = "uav-marl-benchmarl/1"
"""Written into model.zip's info.json."""


def planned_frames(config: TrainConfig) -> int:
    """Frames (world steps) of the whole run: the trainer's chunks, each of whole episode rounds and
    whole batches, cover the budget (the last one may go past it, as an SB3 run's does), and BenchMARL's
    collector stops at its total."""
    chunk = learn_cadence(config, config.run.num_worlds)
    episodes_per_chunk = chunk // config.env.episode.max_steps * config.run.num_worlds
    return math.ceil(config.run.episodes / episodes_per_chunk) * chunk * config.run.num_worlds


def experiment_config(config: TrainConfig, folder: str) -> ExperimentConfig:
    """BenchMARL's experiment config for a run of `config` (BenchMARL's YAML defaults, then the run's)."""
    algorithm, run = config.algorithm, config.run
    settings = algorithm.settings(config)
    frames = planned_frames(config)
    per_batch = algorithm.frames_per_batch(config)
    values: dict[str, Any] = {
        "sampling_device": "cpu", "train_device": "cpu", "buffer_device": "cpu", "share_policy_params": True,
        "gamma": settings.gamma, "lr": settings.learning_rate, "clip_grad_norm": True,
        "clip_grad_val": settings.max_grad_norm, "max_n_iters": None, "max_n_frames": frames,
        "evaluation": False, "render": False, "loggers": [], "create_json": False, "save_folder": folder,
        "restore_file": None, "checkpoint_interval": 0, "checkpoint_at_end": False, "keep_checkpoints_num": None,
    }
    if algorithm.off_policy:
        values.update(off_policy_collected_frames_per_batch=per_batch, off_policy_n_envs_per_worker=run.num_worlds,
                      off_policy_n_optimizer_steps=algorithm.optimizer_steps(config),
                      off_policy_train_batch_size=settings.batch_size, off_policy_memory_size=settings.buffer_size,
                      off_policy_init_random_frames=settings.warmup_steps, soft_target_update=True,
                      polyak_tau=settings.tau)
        if hasattr(settings, "exploration_start"):
            values.update(exploration_eps_init=settings.exploration_start, exploration_eps_end=settings.exploration_end,
                          exploration_anneal_frames=max(1, round(frames * settings.exploration_decay_fraction)))
    else:
        values.update(on_policy_collected_frames_per_batch=per_batch, on_policy_n_envs_per_worker=run.num_worlds,
                      on_policy_n_minibatch_iters=settings.n_epochs, on_policy_minibatch_size=settings.minibatch_size)
    return dataclasses.replace(ExperimentConfig.get_from_yaml(), **values)


def build_experiment(config: TrainConfig, folder: str) -> Experiment:
    """The BenchMARL experiment of a run of `config`, seeded with ``run.seed`` (its folder: `folder`)."""
    algorithm = config.algorithm
    settings = algorithm.settings(config)
    algorithm_config = dataclasses.replace(BENCHMARL_ALGORITHMS[algorithm.benchmarl_name].get_from_yaml(),
                                           **algorithm.algorithm_fields(config))
    model = dataclasses.replace(MlpConfig.get_from_yaml(), num_cells=[settings.hidden_units] * settings.hidden_layers)
    task = UAVTask(env_config=config.env, record_episodes=True)
    return Experiment(task=task, algorithm_config=algorithm_config, model_config=model, seed=config.run.seed,
                      config=experiment_config(config, folder), critic_model_config=dataclasses.replace(model))


def _base_env(env: EnvBase) -> UAVTorchRLEnv:
    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env


def _torch_bytes(value: Any) -> bytes:
    buffer = io.BytesIO()
    torch.save(value, buffer)
    return buffer.getvalue()


def _write_model_zip(path: Path, info: dict[str, Any], tensors: dict[str, Any]) -> None:
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("info.json", json.dumps({"format": FORMAT, **info}))
        for name, value in tensors.items():
            archive.writestr(f"{name}.pt", _torch_bytes(value))


INFO_KEYS = ("algorithm", "env_steps", "gradient_updates", "frames", "exploration_anneal_frames")
"""What model.zip's info.json holds beside its format."""


def read_model_zip(path: Path, data: bytes | None = None,
                   names: tuple[str, ...] = ("policy",)) -> tuple[dict[str, Any], dict[str, Any]]:
    """(info.json, {name: torch state} of the `names` it holds) of a model.zip this module wrote
    (prediction reads the policy alone, not a checkpoint's replay buffer); anything else is a
    one-line CheckpointError, and nothing in it is unpickled (``torch.load(weights_only=True)``)."""
    not_ours = f"{path}: not a BenchMARL model this project wrote"
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as archive:
            info = json.loads(archive.read("info.json").decode())
            if not isinstance(info, dict) or info.get("format") != FORMAT or not set(INFO_KEYS) <= set(info):
                raise CheckpointError(f"{not_ours} (info.json is not in format {FORMAT})")
            held = set(archive.namelist())
            tensors = {name: torch.load(io.BytesIO(archive.read(f"{name}.pt")), weights_only=True)
                       for name in names if f"{name}.pt" in held}
    except CheckpointError:
        raise
    except (zipfile.BadZipFile, KeyError, OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{not_ours} ({err})") from None
    except Exception as err:  # torch.load refusing a pickled object raises UnpicklingError or RuntimeError
        raise CheckpointError(f"{not_ours} (its weights are not plain tensors: {type(err).__name__})") from None
    if "policy" not in tensors:
        raise CheckpointError(f"{not_ours} (no policy.pt)")
    return info, tensors


class BenchMARLModel:
    """A BenchMARL policy acting deterministically, with what `TrainedPolicy` and the final evaluation
    read of a model: ``predict`` on each UAV's observation (shared mode's layout), ``num_timesteps``
    (environment transitions trained on) and ``gradient_updates``."""

    def __init__(self, policy: TensorDictSequential, n_uavs: int, num_timesteps: int, gradient_updates: int) -> None:
        self.policy, self.n_uavs = policy, n_uavs
        self.num_timesteps, self.gradient_updates = num_timesteps, gradient_updates

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Actions (N, 2) for N = B x D observations (N, obs_dim), the UAVs of a world consecutive."""
        observation = np.asarray(observation, dtype=np.float32)
        obs = torch.as_tensor(observation).reshape(-1, self.n_uavs, observation.shape[-1])
        batch = obs.shape[0]
        agents = TensorDict({"observation": obs}, batch_size=[batch, self.n_uavs])
        data = TensorDict({GROUP: agents}, batch_size=[batch])
        exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        with torch.no_grad(), set_exploration_type(exploration):
            actions = self.policy(data).get((GROUP, "action"))
        return actions.reshape(len(observation), -1).numpy(), None

    @classmethod
    def load(cls, path: Path, config: TrainConfig, data: bytes | None = None) -> BenchMARLModel:
        """A run's saved model (`data`: its bytes, read and checked already), on a policy built as the
        run built it. Building it leaves the global random generators as they were."""
        info, tensors = read_model_zip(path, data)
        with tempfile.TemporaryDirectory(prefix="uav-marl-benchmarl-") as folder, global_random_state_kept():
            experiment = build_experiment(config, folder)
            try:
                experiment.policy.load_state_dict(tensors["policy"])
            except (RuntimeError, KeyError) as err:
                raise CheckpointError(f"{path}: cannot be loaded as a {config.run.algo} policy of this run "
                                      f"({str(err).splitlines()[0]})") from None
            experiment.close()
        return cls(experiment.policy, config.env.n_uavs, int(info["env_steps"]), int(info["gradient_updates"]))


class BenchMARLLearner:
    """Trains a BenchMARL experiment one chunk of whole episode rounds at a time (see the module docstring).

    Args:
        config: the run's config (``run.algo`` a BenchMARL algorithm).
        run: the run directory.
        episodes: training episodes done (0 fresh; the checkpoint's on resume).
        checkpoint: the checkpoint to load (None: a fresh experiment).
        state: that checkpoint's state (`read_checkpoint_state`).
    """

    def __init__(self, config: TrainConfig, run: RunDir, episodes: int = 0, checkpoint: CheckpointDir | None = None,
                 state: dict[str, Any] | None = None) -> None:
        self.config = config
        self.folder = tempfile.TemporaryDirectory(prefix="uav-marl-benchmarl-")
        self.experiment = build_experiment(config, self.folder.name)
        self.env = _base_env(self.experiment.collector.env)
        self.n_envs = config.run.num_worlds
        self.chunk_steps = learn_cadence(config, self.n_envs)
        self.frames_per_batch = config.algorithm.frames_per_batch(config)
        self.episodes = episodes
        self.gradient_updates = 0
        if checkpoint is None:
            seed_everything(config.run.seed)  # as BenchMARL's Experiment.run does before its first batch
        else:
            self._load(checkpoint, state)
        self.batches = iter(self.experiment.collector)

    def _load(self, checkpoint: CheckpointDir, state: dict[str, Any]) -> None:
        info, tensors = read_model_zip(checkpoint.model_file, names=("policy", "experiment", "optimizers"))
        missing = {"experiment", "optimizers"} - set(tensors)
        if missing:
            raise CheckpointError(f"{checkpoint.model_file}: not a checkpoint's model "
                                  f"(no {', '.join(sorted(missing))})")
        experiment = self.experiment
        experiment.load_state_dict(tensors["experiment"])
        for group, optimizers in experiment.optimizers.items():
            for name, optimizer in optimizers.items():
                optimizer.load_state_dict(tensors["optimizers"][group][name])
        experiment.policy.load_state_dict(tensors["policy"])
        self.gradient_updates = int(info["gradient_updates"])
        layer = self._explore_layer(GROUP)
        if info["exploration_anneal_frames"] is not None:  # a run extended on resume keeps its schedule
            layer.annealing_num_steps = info["exploration_anneal_frames"]
        self.env.set_sim_state(state["env"])
        experiment.collector.reset()  # the restored current step: the checkpoint's episode continues
        restore_global_random_state(state["random"])

    @property
    def env_steps(self) -> int:
        """Transitions: frames (world steps) times the UAVs, as a shared SB3 run counts them."""
        return int(self.experiment.total_frames) * self.config.env.n_uavs

    def learn(self, bar: tqdm | None) -> list[dict[str, Any]]:
        rows = []
        for _ in range(self.chunk_steps * self.n_envs // self.frames_per_batch):
            batch = next(self.batches)
            self._train_on(batch)
            if bar is not None:
                bar.update(batch.numel())
            sigma = self._exploration_sigma()
            for index, metrics in enumerate(self.env.pop_episode_metrics()):
                self.episodes += 1
                rows.append({"episode": self.episodes, "env_steps": self.env_steps, "world": index % self.n_envs,
                             "exploration_sigma": sigma, **metrics})
        return rows

    def _explore_layer(self, group: str) -> Any:
        policy = self.experiment.group_policies[group]
        return policy[-1] if isinstance(policy, TensorDictSequential) else policy

    def _exploration_sigma(self) -> float:
        sigma = getattr(self._explore_layer(GROUP), "sigma", None)
        return math.nan if sigma is None else float(sigma)

    def _train_on(self, batch: TensorDict) -> None:
        """One iteration of BenchMARL 1.5's ``Experiment._collection_loop`` on a collected batch,
        without its logging, evaluation and checkpoints."""
        experiment = self.experiment
        on_policy, settings = experiment.on_policy, experiment.config
        experiment.total_frames += batch.numel()
        batch = batch.detach()
        for group in experiment.train_group_map:
            group_batch = batch.exclude(*experiment._get_excluded_keys(group)).to(settings.train_device)
            group_batch = experiment.algorithm.process_batch(group, group_batch)
            if not experiment.algorithm.has_rnn:
                group_batch = group_batch.reshape(-1)
            buffer = experiment.replay_buffers[group]
            buffer.extend(group_batch.to(buffer.storage.device))
            minibatches = -(-settings.train_batch_size(on_policy) // settings.train_minibatch_size(on_policy))
            for _ in range(settings.n_optimizer_steps(on_policy) * minibatches):
                experiment._optimizer_loop(group)
                self.gradient_updates += 1
            layer = self._explore_layer(group)
            if hasattr(layer, "step"):  # exploration annealing
                layer.step(batch.numel())
        experiment.collector.update_policy_weights_()
        experiment.n_iters_performed += 1

    def policy(self) -> Policy:
        model = BenchMARLModel(self.experiment.policy, self.config.env.n_uavs, self.env_steps, self.gradient_updates)
        return TrainedPolicy(model, self.config.run.mode, self.config.run.algo)

    def _info(self) -> dict[str, Any]:
        anneal = getattr(self._explore_layer(GROUP), "annealing_num_steps", None)
        return {"algorithm": self.config.algorithm.benchmarl_name, "env_steps": self.env_steps,
                "gradient_updates": self.gradient_updates, "frames": int(self.experiment.total_frames),
                "exploration_anneal_frames": anneal}

    def checkpoint(self, target: CheckpointDir, trainer_state: dict[str, Any], run: RunDir) -> dict[str, str]:
        experiment = self.experiment

        def write_model(tmp: CheckpointDir) -> tuple[dict[str, Any], dict[str, Any]]:
            optimizers = {group: {name: optimizer.state_dict() for name, optimizer in by_name.items()}
                          for group, by_name in experiment.optimizers.items()}
            _write_model_zip(tmp.model_file, self._info(), {"policy": experiment.policy.state_dict(),
                                                            "experiment": experiment.state_dict(),
                                                            "optimizers": optimizers})
            return {"env": self.env.get_sim_state(), "random": global_random_state()}, {}

        return write_checkpoint(target, trainer_state, self.config, run, write_model)

    def save(self, path: Path) -> None:
        _write_model_zip(path, self._info(), {"policy": self.experiment.policy.state_dict()})

    def close(self) -> None:
        """Close BenchMARL's collector and envs and remove its experiment folder."""
        self.experiment.close()
        self.folder.cleanup()

    def manifest_entries(self) -> dict[str, Any]:
        entries = self.config.algorithm.manifest_entries(self.config, self.n_envs)
        entries["benchmarl"]["versions"] = {name: version(name) for name in ("benchmarl", "torchrl", "tensordict")}
        return entries
