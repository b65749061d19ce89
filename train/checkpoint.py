"""Crash-safe checkpoints that load without running code from the files.

A checkpoint holds everything the next training step depends on, so a resumed run continues
exactly where the checkpoint was taken: the SB3 model (weights, optimizers, step counters),
the replay buffer, the simulators (worlds and their generators), the global random states of
numpy, torch and Python and of the action space, the trainer's progress, the config it was
taken under, and a copy of the metrics files as they were.

It is written to a temporary folder, checksummed (SHA-256, recorded in the manifest), then
renamed into place. Nothing in it is a pickle:

- ``state.json`` + ``state.npz``: the project's own state, encoded by `uav_marl.train.state_codec.encode_state`
  into JSON with the arrays in an .npz, read back with ``allow_pickle=False``. Objects are rebuilt only
  as instances of ``uav_marl`` classes (already imported), filled attribute by attribute;
  numpy generators are rebuilt from their bit-generator state;
- ``replay_buffer.npz``: plain arrays, ``allow_pickle=False``;
- ``model.zip``: SB3's own format. SB3 cloudpickles some entries (classes, spaces, schedules,
  the last observation); `load_model` hands SB3 a rebuilt value for every one of them
  (``custom_objects``), so SB3 never unpickles, and refuses a file with any other pickled
  entry. The weights are read by ``torch.load(weights_only=True)`` (SB3's default); weights it
  refuses (pickled objects) are "not a checkpoint this project wrote", never loaded otherwise.
"""

from __future__ import annotations

import collections
import contextlib
import io
import json
import os
import pickle
import random
import shutil
import traceback
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from uav_marl.evaluation_dir import npz_problem
from uav_marl.train.algorithms import build_model
from uav_marl.train.config import TrainConfig, train_config_from_dict, train_config_to_dict
from uav_marl.train.envs import capture_env_state, make_vec_env, restore_env_state
from uav_marl.train.rundir import (
    CheckpointDir,
    CheckpointError,
    LegacyCheckpointError,
    NotARunError,
    RunDir,
    sha256,
    verify_files,
    write_text,
)
from uav_marl.train.state_codec import decode_state, encode_state

__all__ = [
    "FORMAT",
    "CheckpointError",
    "load_checkpoint",
    "load_model",
    "load_run",
    "read_checkpoint_state",
    "read_manifest",
    "save_checkpoint",
    "sha256",
    "verify_checkpoint",
    "write_checkpoint",
    "write_manifest",
]

FORMAT = "uav-marl-checkpoint/2"
"""Written into state.json; format 1 (state.pkl) was a pickle and is refused."""
BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
SB3_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
"""Model attributes SB3 pickles into model.zip that change while training: checkpoints keep
them in state.json instead, and loading takes them from there."""


# --- SB3 models without unpickling -------------------------------------------------------------------


@contextlib.contextmanager
def global_random_state_kept() -> Iterator[None]:
    """Building or loading an SB3 model seeds the global generators; put them back afterwards."""
    states = np.random.get_state(), torch.get_rng_state(), random.getstate()
    try:
        yield
    finally:
        np.random.set_state(states[0])
        torch.set_rng_state(states[1])
        random.setstate(states[2])


def template_model(config: TrainConfig) -> BaseAlgorithm:
    """A fresh model of `config` on a throwaway env (for prediction: `Algorithm.prediction_config`,
    e.g. without a big buffer), built without touching the global generators."""
    with global_random_state_kept():
        return build_model(config, make_vec_env(config))


def _pickled_entries(path: Path, data: bytes | None = None) -> set[str]:
    """Names of the entries of model.zip's data that SB3 would unpickle (`data`: its bytes, read
    already; else the file is read)."""
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as archive:
            data = json.loads(archive.read("data").decode())
    except (zipfile.BadZipFile, KeyError, OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: not a stable-baselines3 model file ({err})") from err
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: not a stable-baselines3 model file")
    return {key for key, value in data.items() if isinstance(value, dict) and ":serialized:" in value}


def load_model(path: Path, config: TrainConfig, venv: VecEnv | None = None,
               sb3_state: dict[str, Any] | None = None,
               restored: Mapping[str, Any] | None = None, data: bytes | None = None) -> BaseAlgorithm:
    """Load an SB3 model of `config`'s algorithm without unpickling anything in the file.

    Every entry SB3 would unpickle is replaced (``custom_objects``) by its value rebuilt from
    the config: a template model from `build_model` on a throwaway env supplies classes,
    spaces, schedules and noise; `sb3_state` the attributes that change while training (from
    a checkpoint; None: a model for prediction only) and `restored` the algorithm's own
    (`Algorithm.restored_objects`, e.g. TD3's exploration schedule). A file with any other pickled
    entry is refused. With `venv`, the model is bound to it for training. With `data` (the file's bytes,
    read and checked already) the model is loaded from memory; `path` then only names it.
    """
    pickled = _pickled_entries(path, data)
    algorithm = config.algorithm
    template = template_model(config if venv is not None else algorithm.prediction_config(config))
    custom: dict[str, Any] = {}
    for key in pickled - set(SB3_STATE):
        if not hasattr(template, key):
            raise CheckpointError(f"{path}: holds a pickled entry '{key}' that uav-marl does not rebuild; "
                                  "refusing to unpickle it (load it with stable-baselines3 directly only if you "
                                  "trust its author)")
        custom[key] = getattr(template, key)
    if venv is not None:
        custom["observation_space"], custom["action_space"] = venv.observation_space, venv.action_space
    sb3_state = {} if sb3_state is None else sb3_state
    for key in SB3_STATE:
        value = sb3_state.get(key)
        if key.startswith("ep_"):  # SB3 keeps episode infos in bounded deques
            value = collections.deque(value or (), maxlen=template._stats_window_size)
        custom[key] = value
    custom.update((key, value) for key, value in (restored or {}).items() if key in custom)
    kwargs: dict[str, Any] = {"env": venv, "force_reset": False} if venv is not None else {}
    try:
        # SB3's load seeds the global generators with the model's seed: a caller's draws stay theirs
        with warnings.catch_warnings(), global_random_state_kept():
            # torch's note on a file pickled with another protocol
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            model = algorithm.model_class.load(path if data is None else io.BytesIO(data), device="cpu",
                                               custom_objects=custom, **kwargs)
    except (pickle.UnpicklingError, ValueError, KeyError, IndexError, RuntimeError, EOFError) as err:
        if isinstance(err, pickle.UnpicklingError) or "weights_only" in str(err) or _raised_in_torch_load(err):
            # torch.load(weights_only=True) refused it; torch's own message advises weights_only=False: never
            raise CheckpointError(f"{path}: not a checkpoint this project wrote (its weights are not plain tensors, "
                                  "and nothing else in it is loaded)") from None
        detail = (str(err).splitlines() or [""])[0]
        raise CheckpointError(f"{path}: cannot be loaded as a {config.run.algo} model of this run "
                              f"({type(err).__name__}: {detail})") from err
    algorithm.loaded(model)
    return model


def _raised_in_torch_load(err: BaseException) -> bool:
    """Whether `err` was raised while torch.load read a weights file (random bytes there fail
    in its unpickler with IndexError or KeyError as well as UnpicklingError)."""
    return any(Path(frame.filename).name in ("serialization.py", "_weights_only_unpickler.py")
               and "torch" in Path(frame.filename).parts for frame in traceback.extract_tb(err.__traceback__))


def load_run(run_dir: str | os.PathLike) -> tuple[Any, TrainConfig, dict[str, str]]:
    """The run's final model (or its latest valid checkpoint's), its config, and where the
    model came from ({"run", "model", "model_sha256": the file's checksum, "trained_sha256": the
    trained model's (`ModelCopy.trained_sha256`; the same but for an archive's acting policy),
    "episodes": training episodes behind it, "planned_episodes": the run's budget, "finished"}),
    verified and loaded without unpickling.

    The model is read whole and checked before it is loaded (`RunDir.read_model`), so a run
    that is training gives a consistent checkpoint: one its trainer prunes or re-saves meanwhile
    is chosen again from the new manifest."""
    run = RunDir(run_dir).check_run()
    config = run.config()
    model = run.read_model()
    source = {"run": str(run.path.resolve()), "model": str(model.path.relative_to(run.path)),
              "model_sha256": model.sha256, "trained_sha256": model.trained_sha256, "episodes": model.episodes,
              "planned_episodes": config.run.episodes, "finished": model.finished}
    return config.algorithm.load_model(model.path, config, model.data), config, source


# --- checkpoints --------------------------------------------------------------------------------------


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
    """Fill the model's replay buffer from `path`; a file `_save_replay_buffer` did not write
    (random bytes, a pickle, object arrays, other arrays or shapes) is a CheckpointError, and
    nothing in it is unpickled."""
    buffer = model.replay_buffer
    not_ours = f"{path}: not a replay buffer this project wrote"
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise CheckpointError(f"{not_ours} (a single array, not an .npz)")
        with data:
            unknown = sorted(set(data.files) - {"pos", "full", *BUFFER_FIELDS})
            if unknown or not {"pos", "full"} <= set(data.files):
                raise CheckpointError(f"{not_ours} (its arrays are {', '.join(sorted(data.files))})")
            for name in BUFFER_FIELDS:
                if name in data:
                    values = data[name]
                    target = getattr(buffer, name, None)
                    if target is None or values.shape[1:] != target.shape[1:] or len(values) > len(target):
                        held = "none" if target is None else f"shape {target.shape}"
                        raise CheckpointError(f"{not_ours} ({name} of shape {values.shape}; the run's buffer holds "
                                              f"{held})")
                    target[:len(values)] = values
            pos = int(data["pos"])
            if not 0 <= pos <= buffer.buffer_size:
                raise CheckpointError(f"{not_ours} (position {pos} outside its {buffer.buffer_size} places)")
            buffer.pos, buffer.full = pos, bool(data["full"])
    except CheckpointError:
        raise
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"{not_ours} ({npz_problem(err)})") from None


def global_random_state() -> dict[str, Any]:
    """The global generators of numpy, torch and Python (every framework's checkpoint keeps them)."""
    return {"numpy": np.random.get_state(), "torch": torch.get_rng_state(), "python": random.getstate()}


def restore_global_random_state(state: dict[str, Any]) -> None:
    """Put back what `global_random_state` returned."""
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])


def _random_state(model: BaseAlgorithm) -> dict[str, Any]:
    return {**global_random_state(), "action_space": model.action_space.np_random.bit_generator.state}


def _restore_random_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    restore_global_random_state(state)
    model.action_space.np_random.bit_generator.state = state["action_space"]


def save_checkpoint(target: CheckpointDir, model: BaseAlgorithm, venv: VecEnv, trainer_state: dict[str, Any],
                    config: TrainConfig, run: RunDir) -> dict[str, str]:
    """Write an SB3 run's checkpoint into `target` atomically (`write_checkpoint`); returns {file name: sha256}."""

    def write_model(tmp: CheckpointDir) -> tuple[dict[str, Any], dict[str, Any]]:
        model.save(tmp.model_file)
        if config.algorithm.off_policy:
            _save_replay_buffer(model, tmp.replay_buffer_file)
        monitor = venv if isinstance(venv, VecMonitor) else None
        state = {"env": capture_env_state(venv), "random": _random_state(model),
                 "monitor": None if monitor is None else {"episode_count": monitor.episode_count},
                 "sb3": {key: getattr(model, key, None) for key in SB3_STATE}}
        return state, config.algorithm.checkpoint_document(model)

    return write_checkpoint(target, trainer_state, config, run, write_model)


CheckpointWriter = Callable[[CheckpointDir], tuple[dict[str, Any], dict[str, Any]]]
"""Writes a framework's files into a checkpoint's staging folder; returns (its state for state.json
and state.npz, entries of state.json beside it)."""


def write_checkpoint(target: CheckpointDir, trainer_state: dict[str, Any], config: TrainConfig, run: RunDir,
                     write_model: CheckpointWriter) -> dict[str, str]:
    """Write a checkpoint into `target` atomically; returns {file name: sha256}.

    `write_model` writes the framework's files (a model.zip at least) and returns its state; this
    adds the trainer's state, `config` and a copy of the run's metrics files, so that a resume can
    check config.yaml and restore lost metrics rows, then checksums every file and renames the
    folder into place.
    """
    tmp = target.staging()
    shutil.rmtree(tmp.path, ignore_errors=True)
    tmp.path.mkdir(parents=True)
    framework_state, entries = write_model(tmp)
    data, arrays = encode_state({"trainer": trainer_state, **framework_state})
    document = {"format": FORMAT, "config": train_config_to_dict(config), **entries, "state": data}
    with open(tmp.state_file, "w") as handle:
        json.dump(document, handle)
    np.savez(tmp.arrays_file, **arrays)
    for kind, rows in trainer_state["rows"].items():
        source = run.metrics_csv(kind)
        shutil.copyfile(source, tmp.metrics_copy(kind))
        copied = tmp.metrics_copy(kind).read_bytes().count(b"\n") - 1
        if copied != rows:
            raise RuntimeError(f"{source}: holds {copied} rows, the trainer counted {rows}")  # a bug
    checksums = {}
    for file in sorted(tmp.path.iterdir()):
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
        checksums[file.name] = sha256(file)
    _fsync_dir(tmp.path)
    # Re-saving under an existing name: move the old one aside first, so a crash leaves either.
    old = target.aside()
    if target.path.exists():
        shutil.rmtree(old.path, ignore_errors=True)
        os.replace(target.path, old.path)
    os.replace(tmp.path, target.path)
    _fsync_dir(target.path.parent)
    shutil.rmtree(old.path, ignore_errors=True)
    return checksums


def verify_checkpoint(folder: Path | CheckpointDir, checksums: dict[str, str]) -> None:
    """Raise CheckpointError unless every file exists with its recorded checksum."""
    folder = folder.path if isinstance(folder, CheckpointDir) else Path(folder)
    verify_files(folder, checksums)


def read_checkpoint_state(checkpoint: CheckpointDir, checksums: dict[str, str]) -> dict[str, Any]:
    """Verify a checkpoint and read its state: {"config": TrainConfig, "restored" (the algorithm's
    `restored_objects`), "trainer", "env", "random", "monitor", "sb3"} (JSON and arrays; nothing is
    unpickled)."""
    verify_files(checkpoint.path, checksums)
    if checkpoint.state_file.name not in checksums:
        raise LegacyCheckpointError(f"checkpoint {checkpoint.name} was written by an older uav-marl (pickled state); "
                              "it cannot be loaded without running code from the file: train the run again")
    try:
        document = json.loads(checkpoint.state_file.read_text())
        if not isinstance(document, dict) or document.get("format") != FORMAT:
            raise CheckpointError(f"checkpoint {checkpoint.name}: state.json is not in format {FORMAT}")
        with np.load(checkpoint.arrays_file, allow_pickle=False) as arrays:
            state = decode_state(document["state"], arrays)
        config = train_config_from_dict(document["config"])
        restored = config.algorithm.restored_objects(document)
    except CheckpointError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise CheckpointError(f"checkpoint {checkpoint.name}: unreadable state ({str(err).splitlines()[0]})") from err
    return {**state, "config": config, "restored": restored}


def load_checkpoint(checkpoint: CheckpointDir, state: dict[str, Any], config: TrainConfig,
                    venv: VecEnv) -> BaseAlgorithm:
    """Load a checkpoint (its state from `read_checkpoint_state`) onto a freshly built `venv`."""
    model = load_model(checkpoint.model_file, config, venv, state["sb3"], state["restored"])
    if config.algorithm.off_policy:
        _load_replay_buffer(model, checkpoint.replay_buffer_file)
    restore_env_state(venv, state["env"])
    if isinstance(venv, VecMonitor) and state["monitor"] is not None:
        venv.episode_count = state["monitor"]["episode_count"]
    _restore_random_state(model, state["random"])
    return model


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    """Atomically write the run manifest (readable as the umask allows)."""
    write_text(path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def read_manifest(path: Path) -> dict[str, Any]:
    """Read the run manifest, with a one-line CheckpointError when it is absent or unreadable."""
    try:
        return RunDir(Path(path).parent).manifest()
    except NotARunError as err:  # this function has always raised CheckpointError
        raise CheckpointError(str(err)) from None

