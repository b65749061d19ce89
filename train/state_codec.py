"""The checkpoint state codec: nested training state as JSON plus arrays, with no pickle.

`encode_state` turns the project's own state (the simulators and their generators, the trainer's
progress, SB3's changing attributes) into JSON-able data with the arrays collected for an .npz;
`decode_state` rebuilds it from data read with ``allow_pickle=False``. Objects are rebuilt only as
instances of already imported ``uav_marl`` classes, filled attribute by attribute; numpy
generators are rebuilt from their bit-generator state. `uav_marl.train.checkpoint` stores the
result as ``state.json`` + ``state.npz``.
"""

from __future__ import annotations

import collections
import enum
import inspect
import sys
from typing import Any

import numpy as np
import torch

from uav_marl.train.rundir import CheckpointError

__all__ = ["BIT_GENERATORS", "StateDecoder", "StateEncoder", "decode_state", "encode_state"]

BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")
"""The numpy bit generators a state may hold."""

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
