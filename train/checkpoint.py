"""Crash-safe checkpoints that load without running code from the files.

A checkpoint holds everything the next training step depends on, so a resumed run continues
exactly where the checkpoint was taken: the SB3 model (weights, optimizers, step counters),
the replay buffer, the simulators (worlds and their generators), the global random states of
numpy, torch and Python and of the action space, the trainer's progress, the config it was
taken under, and a copy of the metrics files as they were.

It is written to a temporary folder, checksummed (SHA-256, recorded in the manifest), then
renamed into place. Nothing in it is a pickle:

- ``state.json`` + ``state.npz``: the project's own state, encoded by `encode_state` into JSON
  with the arrays in an .npz, read back with ``allow_pickle=False``. Objects are rebuilt only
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
import enum
import inspect
import io
import json
import os
import pickle
import random
import shutil
import sys
import traceback
import warnings
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from uav_marl.evaluation import npz_problem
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

__all__ = [
    "FORMAT",
    "CheckpointError",
    "decode_state",
    "encode_state",
    "load_checkpoint",
    "load_model",
    "load_run",
    "read_checkpoint_state",
    "read_manifest",
    "save_checkpoint",
    "sha256",
    "verify_checkpoint",
    "write_manifest",
]

FORMAT = "uav-marl-checkpoint/2"
"""Written into state.json; format 1 (state.pkl) was a pickle and is refused."""
BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
SB3_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
"""Model attributes SB3 pickles into model.zip that change while training: checkpoints keep
them in state.json instead, and loading takes them from there."""
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


# --- the state codec: JSON plus arrays -------------------------------------------------------------


class StateEncoder:
    """Encodes nested state into JSON-able data, collecting arrays into `arrays`.

    Shared mutable objects (and arrays) are written once and referenced after, so aliasing
    survives the round trip as it does under pickle.
    """

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self._ids: dict[int, int] = {}
        self._keep: list[Any] = []  # keeps encoded objects alive, so ids are not reused

    def _array(self, value: np.ndarray) -> str:
        if value.dtype.hasobject:
            raise TypeError("encode_state: object arrays cannot be stored without pickle")
        key = f"a{len(self.arrays)}"
        self.arrays[key] = value if value.flags.c_contiguous else np.array(value, order="C")
        return key

    def _remember(self, value: Any) -> int | None:
        """The reference of an already encoded object, or None (and it is registered)."""
        if id(value) in self._ids:
            return self._ids[id(value)]
        self._ids[id(value)] = len(self._ids)
        self._keep.append(value)
        return None

    def encode(self, value: Any) -> Any:
        if value is None or isinstance(value, (bool, str)):
            return value
        if isinstance(value, int) and type(value) is int:
            return value
        if isinstance(value, float) and type(value) is float:
            return value if np.isfinite(value) else {"$t": "float", "v": repr(value)}
        if isinstance(value, tuple) and type(value) is tuple:
            return {"$t": "tuple", "v": [self.encode(v) for v in value]}
        if isinstance(value, np.generic):
            return {"$t": "scalar", "a": self._array(np.asarray(value))}
        if isinstance(value, np.dtype):
            return {"$t": "dtype", "v": value.str}
        if type(value) in (slice, range):
            return {"$t": type(value).__name__, "v": [self.encode(v) for v in (value.start, value.stop, value.step)]}
        ref = self._ids.get(id(value))
        if ref is not None:
            return {"$t": "ref", "id": ref}
        if isinstance(value, np.ndarray):
            self._remember(value)
            return {"$t": "array", "id": self._ids[id(value)], "a": self._array(value)}
        if isinstance(value, torch.Tensor):
            self._remember(value)
            return {"$t": "tensor", "id": self._ids[id(value)], "a": self._array(value.detach().cpu().numpy())}
        if isinstance(value, np.random.Generator):
            self._remember(value)
            return {"$t": "generator", "id": self._ids[id(value)], **self._bit_generator(value.bit_generator)}
        if isinstance(value, np.random.BitGenerator):
            self._remember(value)
            return {"$t": "bit_generator", "id": self._ids[id(value)], **self._bit_generator(value)}
        if isinstance(value, np.random.SeedSequence):
            return {"$t": "seed_sequence", "entropy": self.encode(value.entropy),
                    "spawn_key": self.encode(tuple(value.spawn_key)), "pool_size": value.pool_size,
                    "n_children_spawned": value.n_children_spawned}
        if type(value) is list:
            self._remember(value)
            return {"$t": "list", "id": self._ids[id(value)], "v": [self.encode(v) for v in value]}
        if type(value) is dict:
            self._remember(value)
            return {"$t": "dict", "id": self._ids[id(value)], "k": [self.encode(k) for k in value],
                    "v": [self.encode(v) for v in value.values()]}
        if type(value) in (set, frozenset):
            return {"$t": type(value).__name__, "v": [self.encode(v) for v in value]}
        if type(value) is collections.deque:
            self._remember(value)
            return {"$t": "deque", "id": self._ids[id(value)], "maxlen": value.maxlen,
                    "v": [self.encode(v) for v in value]}
        if inspect.ismethod(value):
            return {"$t": "method", "self": self.encode(value.__self__), "name": value.__func__.__name__}
        if isinstance(value, enum.Enum):
            return {"$t": "enum", "class": _global_name(type(value)), "name": value.name}
        if isinstance(value, (type, np.ufunc)) or inspect.isfunction(value):
            return {"$t": "ref_global", "name": _global_name(value)}
        return self._object(value)

    def _bit_generator(self, bit_generator: np.random.BitGenerator) -> dict[str, Any]:
        name = type(bit_generator).__name__
        if name not in BIT_GENERATORS:
            raise TypeError(f"encode_state: unsupported bit generator {name}")
        return {"bit_generator": name, "state": self.encode(bit_generator.state)}

    def _object(self, value: Any) -> dict[str, Any]:
        cls = type(value)
        name = _global_name(cls)
        custom = [hook for hook in ("__reduce_ex__", "__reduce__") if getattr(cls, hook) is not getattr(object, hook)]
        if custom:  # a reduce hook names a callable to rebuild the object: not data
            raise TypeError(f"encode_state: {name} defines {custom[0]}; its state cannot be stored as data")
        self._remember(value)
        if _overrides(cls, "__getstate__"):
            attributes = value.__getstate__()
            if not isinstance(attributes, dict):
                raise TypeError(f"encode_state: {name}.__getstate__ returns {type(attributes).__name__}, not a dict")
        else:
            attributes = dict(getattr(value, "__dict__", {}))
            for klass in cls.__mro__:
                slots = getattr(klass, "__slots__", ())
                for slot in (slots,) if isinstance(slots, str) else slots:
                    if slot not in ("__dict__", "__weakref__") and hasattr(value, slot):
                        attributes[slot] = getattr(value, slot)
        return {"$t": "object", "id": self._ids[id(value)], "class": name,
                "d": {key: self.encode(item) for key, item in attributes.items()}}


def _overrides(cls: type, hook: str) -> bool:
    """Whether `cls` defines its own `hook` (Python 3.11 gives every object a __getstate__)."""
    return getattr(cls, hook, None) is not getattr(object, hook, None)


def _global_name(value: Any) -> str:
    module, qualname = getattr(value, "__module__", None), getattr(value, "__qualname__", None)
    if not module or not qualname or "<" in qualname or not _allowed_module(module):
        raise TypeError(f"encode_state: cannot store {value!r} without pickle (only uav_marl classes and "
                        "functions, numpy ufuncs and data)")
    return f"{module}:{qualname}"


def _allowed_module(module: str) -> bool:
    return module == "uav_marl" or module.startswith("uav_marl.") or module == "numpy"


def _resolve_global(name: str) -> Any:
    """A class or function of an already imported uav_marl module (or a numpy ufunc); nothing
    is imported, so a file cannot make us run a module's code."""
    module_name, _, qualname = name.partition(":")
    module = sys.modules.get(module_name)
    if not _allowed_module(module_name) or module is None:
        raise CheckpointError(f"state refers to '{name}', which is not a loaded uav_marl name")
    value: Any = module
    for part in qualname.split("."):
        value = getattr(value, part, None)
    if module_name == "numpy":
        if not isinstance(value, np.ufunc):
            raise CheckpointError(f"state refers to '{name}', which is not a numpy ufunc")
    elif value is None or getattr(value, "__module__", None) != module_name:
        raise CheckpointError(f"state refers to '{name}', which is not defined there")
    return value


class StateDecoder:
    """The inverse of `StateEncoder`, over data read from JSON and an .npz (no pickle)."""

    def __init__(self, arrays: Any) -> None:
        self.arrays = arrays
        self.objects: dict[int, Any] = {}

    def _array(self, key: str) -> np.ndarray:
        if key not in self.arrays:
            raise CheckpointError(f"state refers to array '{key}', which state.npz lacks")
        return np.array(self.arrays[key])

    def decode(self, node: Any) -> Any:
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        if isinstance(node, list) or not isinstance(node, dict) or "$t" not in node:
            raise CheckpointError("state.json: not written by uav-marl (unexpected node)")
        kind = node["$t"]
        if kind == "ref":
            if node["id"] not in self.objects:
                raise CheckpointError("state.json: reference to an object not seen before")
            return self.objects[node["id"]]
        if kind == "float":
            return float(node["v"])
        if kind == "tuple":
            return tuple(self.decode(v) for v in node["v"])
        if kind in ("set", "frozenset"):
            return (set if kind == "set" else frozenset)(self.decode(v) for v in node["v"])
        if kind == "scalar":
            return self._array(node["a"])[()]
        if kind == "dtype":
            return np.dtype(node["v"])
        if kind in ("slice", "range"):
            return (slice if kind == "slice" else range)(*(self.decode(v) for v in node["v"]))
        if kind == "array":
            return self._register(node, self._array(node["a"]))
        if kind == "tensor":
            return self._register(node, torch.from_numpy(self._array(node["a"])))
        if kind in ("generator", "bit_generator"):
            if node["bit_generator"] not in BIT_GENERATORS:
                raise CheckpointError(f"state.json: unknown bit generator {node['bit_generator']!r}")
            bit_generator = getattr(np.random, node["bit_generator"])()
            bit_generator.state = self.decode(node["state"])
            return self._register(node, np.random.Generator(bit_generator) if kind == "generator" else bit_generator)
        if kind == "seed_sequence":
            return np.random.SeedSequence(self.decode(node["entropy"]), spawn_key=self.decode(node["spawn_key"]),
                                          pool_size=node["pool_size"], n_children_spawned=node["n_children_spawned"])
        if kind == "list":
            out: list[Any] = self._register(node, [])
            out.extend(self.decode(v) for v in node["v"])
            return out
        if kind == "dict":
            mapping: dict[Any, Any] = self._register(node, {})
            for key, value in zip(node["k"], node["v"], strict=True):
                mapping[self.decode(key)] = self.decode(value)
            return mapping
        if kind == "deque":
            queue: collections.deque = self._register(node, collections.deque(maxlen=node["maxlen"]))
            queue.extend(self.decode(v) for v in node["v"])
            return queue
        if kind == "ref_global":
            return _resolve_global(node["name"])
        if kind == "enum":
            cls = _resolve_global(node["class"])
            if not (isinstance(cls, type) and issubclass(cls, enum.Enum)) or node["name"] not in cls.__members__:
                raise CheckpointError(f"state.json: '{node['class']}.{node['name']}' is not an enum member")
            return cls[node["name"]]
        if kind == "method":
            owner = self.decode(node["self"])
            method = getattr(type(owner), node["name"], None)
            if not inspect.isfunction(method):
                raise CheckpointError(f"state.json: '{node['name']}' is not a method of {type(owner).__name__}")
            return method.__get__(owner)
        if kind == "object":
            cls = _resolve_global(node["class"])
            try:  # a bare instance, as pickle makes one: no constructor of the class runs
                obj = self._register(node, object.__new__(cls))
            except TypeError as err:
                raise CheckpointError(f"state.json: '{node['class']}' is not a plain uav_marl class") from err
            attributes = {key: self.decode(value) for key, value in node["d"].items()}
            if _overrides(cls, "__setstate__"):
                obj.__setstate__(attributes)  # the class's own code, given plain data, as pickle would call it
            else:
                for key, value in attributes.items():
                    object.__setattr__(obj, key, value)
            return obj
        raise CheckpointError(f"state.json: unknown node type {kind!r}")

    def _register(self, node: dict[str, Any], value: Any) -> Any:
        self.objects[node["id"]] = value
        return value


def encode_state(state: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """(JSON-able data, arrays) for `state`; see `decode_state`."""
    encoder = StateEncoder()
    return encoder.encode(state), encoder.arrays


def decode_state(data: Any, arrays: Any) -> Any:
    """Rebuild what `encode_state` encoded (arrays: a mapping such as an open NpzFile)."""
    return StateDecoder(arrays).decode(data)


# --- SB3 models without unpickling -------------------------------------------------------------------


@contextlib.contextmanager
def _global_random_state_kept() -> Iterator[None]:
    """Building a template model seeds the global generators; put them back afterwards."""
    states = np.random.get_state(), torch.get_rng_state(), random.getstate()
    try:
        yield
    finally:
        np.random.set_state(states[0])
        torch.set_rng_state(states[1])
        random.setstate(states[2])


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
    template_config = config if venv is not None else algorithm.prediction_config(config)  # e.g. no big buffer
    with _global_random_state_kept():
        template = build_model(template_config, make_vec_env(template_config))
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
        with warnings.catch_warnings():  # torch's note on a file pickled with another protocol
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


def load_run(run_dir: str | os.PathLike) -> tuple[BaseAlgorithm, TrainConfig, dict[str, str]]:
    """The run's final model (or its latest valid checkpoint's), its config, and where the
    model came from ({"run", "model", "model_sha256", "episodes": training episodes behind it,
    "planned_episodes": the run's budget, "finished"}), verified and loaded without unpickling.

    The model is read whole and checked before it is loaded (`RunDir.read_model`), so a run
    that is training gives a consistent checkpoint: one its trainer prunes or re-saves meanwhile
    is chosen again from the new manifest."""
    run = RunDir(run_dir).check_run()
    config = run.config()
    model = run.read_model()
    source = {"run": str(run.path.resolve()), "model": str(model.path.relative_to(run.path)),
              "model_sha256": model.sha256, "episodes": model.episodes,
              "planned_episodes": config.run.episodes, "finished": model.finished}
    return load_model(model.path, config, data=model.data), config, source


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


def _random_state(model: BaseAlgorithm) -> dict[str, Any]:
    return {"numpy": np.random.get_state(), "torch": torch.get_rng_state(), "python": random.getstate(),
            "action_space": model.action_space.np_random.bit_generator.state}


def _restore_random_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


def save_checkpoint(target: CheckpointDir, model: BaseAlgorithm, venv: VecEnv, trainer_state: dict[str, Any],
                    config: TrainConfig, run: RunDir) -> dict[str, str]:
    """Write a checkpoint into `target` atomically; returns {file name: sha256}.

    Besides the model and the simulators it keeps `config` and a copy of the run's metrics
    files, so that a resume can check config.yaml and restore lost metrics rows.
    """
    tmp = target.staging()
    shutil.rmtree(tmp.path, ignore_errors=True)
    tmp.path.mkdir(parents=True)
    model.save(tmp.model_file)
    if config.algorithm.off_policy:
        _save_replay_buffer(model, tmp.replay_buffer_file)
    monitor = venv if isinstance(venv, VecMonitor) else None
    state = {"trainer": trainer_state, "env": capture_env_state(venv), "random": _random_state(model),
             "monitor": None if monitor is None else {"episode_count": monitor.episode_count},
             "sb3": {key: getattr(model, key, None) for key in SB3_STATE}}
    data, arrays = encode_state(state)
    document = {"format": FORMAT, "config": train_config_to_dict(config),
                **config.algorithm.checkpoint_document(model), "state": data}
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

