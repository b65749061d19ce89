"""Named registries: the one place that maps a config name to its implementation.

Each extensible choice of the model (path-loss model, LoS mode, fading sampler, action mapping,
reward kind, wind coupling, wind components, controllers, training algorithms) has a `Registry`
next to its implementations. A registry keyed by a config field (``Registry("channel.model")``)
also widens that field's validation: a name registered at run time is accepted by the config
without editing its ``Literal`` (which lists the built-in names for the CLI and type checkers).
An unknown name is a `ConfigError` that lists the allowed names and the closest one; nothing
falls through to a default.

This module is part of the config layer and imports nothing of the simulator: the core fills
the registries when it is imported (``import uav_marl`` does that).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any, Generic, TypeVar, overload

from uav_marl.config.fields import FIELD_REGISTRIES, ConfigError, did_you_mean

T = TypeVar("T")


class UnknownNameError(ConfigError, KeyError):
    """A name that is not in its registry (a ConfigError, and a KeyError for mapping code)."""

    __str__ = BaseException.__str__  # KeyError would quote the message


class Registry(Mapping[str, T], Generic[T]):
    """An ordered mapping name -> implementation with strict lookup.

    Args:
        key: what the names select: a config field path such as ``"channel.model"`` (then config
            validation of that field accepts every registered name) or a plain label.
        base: when given, only subclasses of it can be registered.
        field: whether `key` is a config field path (default: it contains a dot).
    """

    def __init__(self, key: str, base: type | None = None, field: bool | None = None) -> None:
        self.key = key
        self.base = base
        self._entries: dict[str, T] = {}
        if ("." in key) if field is None else field:
            FIELD_REGISTRIES[key] = self  # the latest wins, so that reloading a module works

    @overload
    def register(self, name: str) -> Callable[[T], T]: ...

    @overload
    def register(self, name: str, entry: T) -> T: ...

    def register(self, name: str, entry: Any = None) -> Any:
        """Add `entry` under `name` (or use as a decorator: ``@REGISTRY.register("name")``)."""
        if entry is None:
            return lambda value: self.register(name, value)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{self.key}: a registered name must be a non-empty string, got {name!r}")
        if name in self._entries:
            raise ValueError(f"{self.key}: '{name}' is registered already; unregister it first")
        if self.base is not None and not (isinstance(entry, type) and issubclass(entry, self.base)):
            raise TypeError(f"{self.key}: '{name}' must be a subclass of {self.base.__name__}, got {entry!r}")
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> T:
        """Remove `name` and return what it held."""
        if name not in self._entries:
            raise self.unknown(name)
        return self._entries.pop(name)

    def unknown(self, name: Any) -> UnknownNameError:
        """The error for a name that is not registered."""
        return UnknownNameError(f"{self.key}: got {name!r}; allowed: {', '.join(map(repr, self))}"
                                f"{did_you_mean(name, self)}")

    def __getitem__(self, name: str) -> T:
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise self.unknown(name) from None

    def __contains__(self, name: object) -> bool:
        try:
            return name in self._entries
        except TypeError:  # unhashable
            return False

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.key!r}: {', '.join(self)})"


__all__ = ["FIELD_REGISTRIES", "Registry", "UnknownNameError", "did_you_mean"]
