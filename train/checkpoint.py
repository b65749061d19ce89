"""Crash-safe checkpoints: written to a temporary folder, checksummed, then renamed in place.

A checkpoint holds everything the next training step depends on, so a resumed run continues
exactly where the checkpoint was taken: the SB3 model (weights, optimizers, step counters,
last observation), the replay buffer, the simulators (worlds and their generators), and the
global random states of numpy, torch and Python, and of the action space.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from uav_marl.config import atomic_write_text
from uav_marl.train.algorithms import algorithm_class
from uav_marl.train.envs import capture_env_state, restore_env_state

BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated or corrupted (its checksum does not match)."""


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _save_replay_buffer(model: OffPolicyAlgorithm, path: Path) -> None:
    buffer = model.replay_buffer
    size = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: getattr(buffer, name)[:size] for name in BUFFER_FIELDS if getattr(buffer, name, None) is not None}
    np.savez(path, pos=buffer.pos, full=buffer.full, **arrays)


def _load_replay_buffer(model: OffPolicyAlgorithm, path: Path) -> None:
    buffer = model.replay_buffer
    with np.load(path) as data:
        for name in BUFFER_FIELDS:
            if name in data:
                values = data[name]
                getattr(buffer, name)[:len(values)] = values
        buffer.pos, buffer.full = int(data["pos"]), bool(data["full"])


def _random_state(model: BaseAlgorithm) -> dict[str, Any]:
    return {"numpy": np.random.get_state(), "torch": torch.get_rng_state(), "python": random.getstate(),
            "action_space": model.action_space.np_random.bit_generator.state}


def _restore_random_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


def save_checkpoint(folder: Path, model: BaseAlgorithm, venv: VecEnv, trainer_state: dict[str, Any]) -> dict[str, str]:
    """Write a checkpoint into `folder` atomically; returns {file name: sha256}."""
    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    if isinstance(model, OffPolicyAlgorithm):
        _save_replay_buffer(model, tmp / "replay_buffer.npz")
    monitor = venv if isinstance(venv, VecMonitor) else None
    state = {"trainer": trainer_state, "env": capture_env_state(venv), "random": _random_state(model),
             "monitor": None if monitor is None else {"episode_count": monitor.episode_count}}
    with open(tmp / "state.pkl", "wb") as handle:
        pickle.dump(state, handle, protocol=pickle.HIGHEST_PROTOCOL)
    checksums = {}
    for file in sorted(tmp.iterdir()):
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
        checksums[file.name] = sha256(file)
    _fsync_dir(tmp)
    # Re-saving under an existing name: move the old one aside first, so a crash leaves either.
    old = folder.with_name(f".{folder.name}.old")
    if folder.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(folder, old)
    os.replace(tmp, folder)
    _fsync_dir(folder.parent)
    shutil.rmtree(old, ignore_errors=True)
    return checksums


def verify_checkpoint(folder: Path, checksums: dict[str, str]) -> None:
    """Raise CheckpointError unless every file exists with its recorded checksum."""
    for name, expected in checksums.items():
        path = folder / name
        if not path.is_file():
            raise CheckpointError(f"checkpoint {folder.name}: {name} is missing")
        actual = sha256(path)
        if actual != expected:
            raise CheckpointError(f"checkpoint {folder.name}: {name} is corrupted or truncated "
                                  f"(sha256 {actual[:12]}..., manifest says {expected[:12]}...)")


def load_checkpoint(folder: Path, checksums: dict[str, str], algo: str, venv: VecEnv) -> tuple[BaseAlgorithm, dict]:
    """Verify and load a checkpoint onto a freshly built `venv`; returns (model, trainer state)."""
    verify_checkpoint(folder, checksums)
    model = algorithm_class(algo).load(folder / "model.zip", env=venv, device="cpu", force_reset=False)
    if isinstance(model, OffPolicyAlgorithm):
        _load_replay_buffer(model, folder / "replay_buffer.npz")
    with open(folder / "state.pkl", "rb") as handle:
        state = pickle.load(handle)  # our own file, verified against the manifest above
    restore_env_state(venv, state["env"])
    if isinstance(venv, VecMonitor) and state["monitor"] is not None:
        venv.episode_count = state["monitor"]["episode_count"]
    _restore_random_state(model, state["random"])
    return model, state["trainer"]


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    """Atomically write the run manifest."""
    atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def read_manifest(path: Path) -> dict[str, Any]:
    """Read the run manifest, with a clear error when it is absent or unreadable."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as err:
        raise CheckpointError(f"{path.parent}: no manifest.json; is this a run directory?") from err
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: unreadable manifest ({err})") from err
