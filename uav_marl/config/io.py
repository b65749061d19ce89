"""Building configs: presets by name, overrides, and strict dict/YAML/JSON round trips."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from uav_marl.config.fields import ConfigError, did_you_mean, is_integer, switches
from uav_marl.config.sections import SECTIONS, EnvConfig, WindConfig

T = TypeVar("T")

WIND_PRESETS: dict[str, frozenset[str]] = {
    "none": frozenset(),
    "constant": frozenset({"constant"}),
    "shear": frozenset({"shear"}),
    "gust": frozenset({"gust"}),
    "turbulence": frozenset({"turbulence"}),
    "paper": frozenset({"constant", "shear", "gust", "turbulence"}),
}
"""Wind presets: the wind components each turns on, by their `WindConfig` switches. Every switch a
preset does not name is off (a component added later too); the magnitudes stay the paper's."""


def wind_switches(preset: str) -> dict[str, bool]:
    """The `WindConfig` switches that wind preset `preset` sets: on for the components it names,
    off for every other.

    Raises:
        ConfigError: for an unknown preset, or one naming a component that has no switch.
    """
    if preset not in WIND_PRESETS:
        raise ConfigError(f"wind: unknown preset '{preset}'; allowed: {', '.join(WIND_PRESETS)}"
                          f"{did_you_mean(preset, WIND_PRESETS)}")
    named, known = WIND_PRESETS[preset], switches(WindConfig)
    unknown = sorted(set(named) - set(known))
    if unknown:
        raise ConfigError(f"wind preset '{preset}': got {', '.join(unknown)}; allowed: the wind switches "
                          f"{', '.join(known)}")
    return {name: name in named for name in known}

ENV_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "no_wind": {"wind": "none"},
    "deterministic": {"wind": "none", "channel.los": "expected", "channel.shadowing": False,
                      "channel.fading": False},
    "gps_denied": {"observation.position_source": "dead_reckoning"},
    "aerial": {"channel.model": "uma_av"},
}
"""Environment presets: overrides on top of the paper's defaults."""

_EVAL_B_CYCLE = ((-180.0, 380.0), (180.0, 380.0), (-180.0, -380.0), (180.0, -380.0),
                 (-180.0, 0.0), (180.0, 0.0))


def hotspot_layout(n_uavs: int) -> dict[str, Any]:
    """Overrides that place `n_uavs` hotspots (and the evaluation starts) in the paper's pattern.

    Hotspot centres alternate x = -350 / +350 m and are spread evenly in y over [-550, 550] m;
    for three this is exactly the paper's layout. 'eval-a' lines the UAVs up on x = 0 over
    y in [180, -180]; 'eval-b' cycles through the paper's three points and their mirrors.
    """
    if not is_integer(n_uavs) or not 1 <= n_uavs <= 16:
        raise ConfigError(f"n_uavs: got {n_uavs!r}; allowed: an integer from 1 to 16")
    n_uavs = int(n_uavs)

    def spread(lo: float, hi: float) -> list[float]:
        return [0.0] if n_uavs == 1 else [lo + (hi - lo) * k / (n_uavs - 1) for k in range(n_uavs)]

    centres = [(-350.0 if k % 2 == 0 else 350.0, y) for k, y in enumerate(spread(-550.0, 550.0))]
    return {
        "hotspots.centres": centres,
        "episode.eval_a_starts": [(0.0, y) for y in spread(180.0, -180.0)],
        "episode.eval_b_starts": [_EVAL_B_CYCLE[k % len(_EVAL_B_CYCLE)] for k in range(n_uavs)],
    }


def _unknown_key(path: str, key: str, valid: list[str]) -> ConfigError:
    return ConfigError(f"unknown key '{path}{key}'{did_you_mean(key, valid)} Valid keys: {', '.join(valid)}")


def section_from_dict(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
    """Build dataclass `cls` from a mapping, rejecting unknown keys with the closest valid name."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path.rstrip('.') or cls.__name__}: got {type(data).__name__}; expected a mapping")
    valid = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    for key in data:
        if key not in valid:
            raise _unknown_key(path, str(key), valid)
    return cls(**data)


def config_from_dict(data: Mapping[str, Any]) -> EnvConfig:
    """Strictly build an EnvConfig from nested mappings (as written by `config_to_dict`)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"config: got {type(data).__name__}; expected a mapping of sections")
    for key in data:
        if key not in SECTIONS:
            raise _unknown_key("", str(key), list(SECTIONS))
    sections = {name: section_from_dict(SECTIONS[name], data[name], f"{name}.")
                for name in SECTIONS if name in data}
    return EnvConfig(**sections)


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict of a config dataclass (tuples become lists), for YAML/JSON."""

    def plain(value: Any) -> Any:
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(dataclasses.asdict(config))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh temporary path beside `path`, moved onto `path` when the block succeeds.

    Readers see the old file or the whole new one, never a part; if the block raises, the
    temporary file is removed and `path` is untouched. The temporary file does not exist yet:
    the writer creates it, so it gets the usual permissions (the umask's), and its name keeps the
    suffix (``.name.<random>.tmp.gif``) for writers that choose a format by suffix (imageio,
    matplotlib, numpy's ``.npz``). The project's one atomic-write helper::

        with atomic_path(out) as tmp:
            figure.savefig(tmp)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:12]}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` to `path` atomically and durably (flushed to disk before the rename)."""
    with atomic_path(path) as tmp, open(tmp, "x") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


class UniqueKeyLoader(yaml.SafeLoader):
    """A YAML loader that refuses a key given twice in one mapping (plain YAML keeps the last, so a
    repeated section would silently replace the first)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        keys = [self.construct_object(key, deep=deep) for key, _ in node.value]
        twice = sorted({str(k) for k in keys if keys.count(k) > 1})
        if twice:
            raise ConfigError(f"line {node.start_mark.line + 1}: {', '.join(twice)} given twice (duplicate key)")
        return super().construct_mapping(node, deep=deep)


def unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """`json.loads`'s object_pairs_hook that refuses a key given twice in one object."""
    keys = [k for k, _ in pairs]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ConfigError(f"{', '.join(twice)} given twice (duplicate key)")
    return dict(pairs)


def read_mapping(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML (.yaml/.yml) or JSON (.json) file into a dict; a key given twice, binary data
    and malformed text are ConfigErrors naming the file."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml", ".json"):
        raise ConfigError(f"{path}: unknown config file type '{path.suffix}'; allowed: .yaml, .yml, .json")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        text = "\x00"
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text file (binary data); give a YAML or JSON file")
    try:
        data = json.loads(text, object_pairs_hook=unique_pairs) if path.suffix == ".json" \
            else yaml.load(text, Loader=UniqueKeyLoader)  # a SafeLoader subclass: no code runs
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"{path}: not valid {path.suffix[1:].upper()}: {err}") from err
    return {} if data is None else data


def write_mapping(data: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Atomically write a mapping as YAML or JSON, chosen by the file suffix."""
    path = Path(path)
    if path.suffix == ".json":
        text = json.dumps(data, indent=2) + "\n"
    elif path.suffix in (".yaml", ".yml"):
        text = yaml.safe_dump(dict(data), sort_keys=False)
    else:
        raise ConfigError(f"{path}: unknown config file type '{path.suffix}'; allowed: .yaml, .yml, .json")
    atomic_write_text(path, text)


def load_config(path: str | os.PathLike) -> EnvConfig:
    """Load an EnvConfig from a YAML or JSON file."""
    return config_from_dict(read_mapping(path))


def save_config(config: EnvConfig, path: str | os.PathLike) -> None:
    """Save an EnvConfig as YAML or JSON (atomic)."""
    write_mapping(config_to_dict(config), path)


def _flatten_overrides(overrides: Mapping[str, Any]) -> list[tuple[str, str | None, Any]]:
    """Turn override keywords into (section, field or None, value) triples, in a fixed order."""
    triples: list[tuple[str, str | None, Any]] = []
    if "n_uavs" in overrides:
        triples += [(*key.split("."), value) for key, value in hotspot_layout(overrides["n_uavs"]).items()]
    for key, value in overrides.items():
        if key == "n_uavs":
            continue
        if key == "max_cycles":
            triples.append(("episode", "max_steps", value))
            continue
        section, sep, name = key.replace("__", ".").partition(".")
        if section not in SECTIONS:
            raise _unknown_key("", section, [*SECTIONS, "n_uavs", "max_cycles"])
        triples.append((section, name if sep else None, value))
    return triples


def _resolve_base(config: EnvConfig | Mapping[str, Any] | str | os.PathLike | None) -> dict[str, Any]:
    if config is None:
        return config_to_dict(EnvConfig())
    if isinstance(config, EnvConfig):
        return config_to_dict(config)
    if isinstance(config, Mapping):
        return config_to_dict(config_from_dict(config))
    if isinstance(config, str) and config in ENV_PRESETS:
        return config_to_dict(make_config(None, **ENV_PRESETS[config]))
    if isinstance(config, (str, os.PathLike)) and Path(config).suffix in (".yaml", ".yml", ".json"):
        return config_to_dict(load_config(config))
    raise ConfigError(f"config: got {config!r}; allowed: an EnvConfig, a mapping, a YAML/JSON path, "
                      f"or a preset name ({', '.join(ENV_PRESETS)})"
                      + (did_you_mean(config, ENV_PRESETS) if isinstance(config, str) else ""))


def make_config(config: EnvConfig | Mapping[str, Any] | str | os.PathLike | None = None,
                **overrides: Any) -> EnvConfig:
    """Resolve a config from a base and keyword overrides.

    Args:
        config: None (the paper's defaults), an EnvConfig, a nested mapping, a preset name
            (see ENV_PRESETS) or a path to a YAML/JSON file.
        **overrides: ``section=dict(...)`` merges fields into a section; ``wind="gust"`` picks a
            wind preset; ``section__field=value`` (or ``**{"section.field": value}``) sets one
            field; ``n_uavs=N`` lays out N hotspots and evaluation starts; ``max_cycles=N`` is
            PettingZoo's name for ``episode__max_steps``.

    Returns:
        The validated, frozen EnvConfig.

    Raises:
        ConfigError: naming the offending key or field and what is allowed.
    """
    data = _resolve_base(config)
    for section, name, value in _flatten_overrides(overrides):
        if name is not None:
            data[section][name] = value
        elif isinstance(value, str) and section == "wind":
            data["wind"].update(wind_switches(value))
        elif isinstance(value, SECTIONS[section]):
            data[section] = config_to_dict(value)
        elif isinstance(value, Mapping):
            data[section].update(value)
        else:
            raise ConfigError(f"{section}: got {value!r}; allowed: a mapping of its fields"
                              + (" or a wind preset name" if section == "wind" else ""))
    return config_from_dict(data)


SCENARIOS = ("random", "eval-a", "eval-b")
"""Start layouts: training starts uniform in the area, and the paper's two evaluation layouts."""
EVAL_SCENARIOS = ("eval-a", "eval-b")
"""The paper's evaluation layouts (fixed starts and wind direction)."""


def scenario_config(config: EnvConfig, scenario: str) -> EnvConfig:
    """`config` set up for `scenario`: its start layout, and for the evaluation layouts the
    fixed wind direction ``episode.eval_wind_direction_deg`` (training draws it per episode)."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario: got {scenario!r}; allowed: {', '.join(SCENARIOS)}")
    episode = dataclasses.replace(config.episode, start=scenario)
    if scenario == "random":
        return dataclasses.replace(config, episode=episode)
    wind = dataclasses.replace(config.wind, direction_deg=config.episode.eval_wind_direction_deg)
    return dataclasses.replace(config, episode=episode, wind=wind)
