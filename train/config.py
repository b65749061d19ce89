"""Training configuration: the run, every registered algorithm's hyperparameters (the paper's as
defaults; `uav_marl.train.algorithms` owns the sections) and the environment.

Presets share one code path and differ in budget: ``paper`` (46k episodes of 256 steps,
evaluation every 500 episodes), ``quick`` (a real learning run of minutes on 2 CPU cores) and
``smoke`` (seconds, for tests); each algorithm adds its own section's overrides to them.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from uav_marl.config import (
    ConfigError,
    EnvConfig,
    config_from_dict,
    config_to_dict,
    did_you_mean,
    make_config,
    read_mapping,
    section_from_dict,
    write_mapping,
)
from uav_marl.config.fields import Section, bounded
from uav_marl.train.algorithms import ALGORITHMS, Algorithm


@dataclass(frozen=True)
class RunConfig(Section):
    """What to train, for how long, and how it is evaluated and checkpointed."""

    section = "run"
    algo: Annotated[Literal["td3", "ppo"], tyro.conf.arg(aliases=("--algo",))] = "td3"
    """Algorithm (a name of `uav_marl.train.algorithms.ALGORITHMS`)."""
    mode: Annotated[Literal["centralized", "shared"], tyro.conf.arg(aliases=("--mode",))] = "centralized"
    """'centralized': one agent controls all UAVs; 'shared': one policy acting for each UAV."""
    vec_env: Literal["native", "supersuit", "dummy"] = "native"
    """Environment backend: the native batched VecEnv; SuperSuit (shared only); or SB3's
    DummyVecEnv over the gymnasium centralized env (centralized only)."""
    num_worlds: int = bounded(1, ge=1, le=4096)
    """Worlds simulated in parallel (each episode round yields this many episodes)."""
    episodes: int = bounded(46_000, ge=1, le=100_000_000)
    """Training episodes (of episode.max_steps steps), counted over all worlds."""
    eval_every_episodes: int = bounded(500, ge=1, le=100_000_000)
    """Evaluate on eval-a and eval-b after about this many training episodes."""
    eval_episodes: int = bounded(1, ge=1, le=10_000)
    """Episodes (fixed seeds) per evaluation scenario."""
    checkpoint_every_episodes: int = bounded(500, ge=1, le=100_000_000)
    """Checkpoint after about this many training episodes (and at the end and on Ctrl-C)."""
    keep_checkpoints: int = bounded(2, ge=1, le=1000)
    """Most recent checkpoints kept on disk."""
    seed: Annotated[int, tyro.conf.arg(aliases=("--seed",))] = bounded(0, ge=0, le=2**31 - 1)
    """Seed of the environments, the networks and the exploration."""
    torch_threads: int = bounded(1, ge=1, le=256)
    """torch intra-op threads (1 measured fastest on 2 cores, SPEC section 8)."""
    progress: bool = True
    """Show a progress bar."""

    def _check(self) -> None:
        if self.num_worlds > self.episodes:
            self.fail("num_worlds", f"got {self.num_worlds}; allowed: at most run.episodes = {self.episodes} (every "
                      f"world trains a whole episode in each round, so {self.num_worlds} worlds would train "
                      f"{self.num_worlds} episodes)")
        if self.vec_env == "supersuit" and self.mode != "shared":
            self.fail("vec_env", "got 'supersuit'; allowed only with run.mode 'shared'")
        if self.vec_env == "dummy" and self.mode != "centralized":
            self.fail("vec_env", "got 'dummy'; allowed only with run.mode 'centralized'")


def train_sections() -> dict[str, type[Section]]:
    """The sections of a TrainConfig but ``env``, by key: ``run``, then every registered algorithm's."""
    return {"run": RunConfig, **{algorithm.key: algorithm.section for algorithm in ALGORITHMS.values()}}


def unknown_section(key: Any) -> ConfigError:
    """The error for a key of a TrainConfig that is neither a section nor ``env``."""
    valid = [*train_sections(), "env"]
    return ConfigError(f"unknown key '{key}'{did_you_mean(key, valid)} Valid keys: {', '.join(valid)}")


@dataclass(frozen=True, init=False)
class TrainConfig:
    """A whole training run: run settings, every registered algorithm's hyperparameters, and the env.

    An algorithm's section is an attribute named by its key (``config.td3``); ``run.algo`` says
    which one trains. Build one as ``TrainConfig(run=..., td3=..., env=...)`` (a section not given
    has its defaults); ``dataclasses.replace(config, td3=...)`` works the same way.
    """

    run: RunConfig
    env: EnvConfig
    sections: tuple[Section, ...]
    """Every registered algorithm's section, in the registry's order."""

    def __init__(self, run: RunConfig | None = None, env: EnvConfig | None = None,
                 sections: tuple[Section, ...] = (), **by_key: Section) -> None:
        run = RunConfig() if run is None else run
        env = EnvConfig() if env is None else env
        for key, value, cls in (("run", run, RunConfig), ("env", env, EnvConfig)):
            if not isinstance(value, cls):
                raise ConfigError(f"{key}: got {type(value).__name__}; expected {cls.__name__}")
        classes = {key: cls for key, cls in train_sections().items() if key != "run"}
        given = {**{type(section).section: section for section in sections}, **by_key}
        for key, value in given.items():
            if key not in classes:
                raise unknown_section(key)
            if not isinstance(value, classes[key]):
                raise ConfigError(f"{key}: got {type(value).__name__}; expected {classes[key].__name__}")
        object.__setattr__(self, "run", run)
        object.__setattr__(self, "env", env)
        object.__setattr__(self, "sections", tuple(given.get(key) or cls() for key, cls in classes.items()))
        self.algorithm.check(self)

    def __getattr__(self, name: str) -> Any:
        """The section of the registered algorithm whose key is `name` (``config.td3``)."""
        if not name.startswith("_"):
            for section in self.__dict__.get("sections", ()):
                if section.section == name:
                    return section
        raise AttributeError(f"'{type(self).__name__}' object has no attribute '{name}'")

    @property
    def algorithm(self) -> Algorithm:
        """The algorithm that ``run.algo`` names."""
        return ALGORITHMS[self.run.algo]

    @property
    def rounds(self) -> int:
        """Episode rounds: every world runs one episode per round."""
        return -(-self.run.episodes // self.run.num_worlds)

    @property
    def total_steps(self) -> int:
        """Environment transitions over the whole run (all worlds and, in shared mode, agents)."""
        return self.rounds * self.run.num_worlds * self.env.episode.max_steps * self.agents_per_world

    @property
    def agents_per_world(self) -> int:
        """SB3 environments per world: 1 centralized, one per UAV shared."""
        return 1 if self.run.mode == "centralized" else self.env.n_uavs


TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "quick": {
        "run": {"num_worlds": 8, "episodes": 960, "eval_every_episodes": 80, "eval_episodes": 2,
                "checkpoint_every_episodes": 160},
        # The paper's polar heading mapping puts its +-180 deg seam where a tanh actor saturates;
        # on this budget centralized TD3 then parks UAVs on the west edge (see README, Model).
        "env": {"uavs": {"action_mapping": "cartesian"}},
    },
    "smoke": {
        "run": {"num_worlds": 2, "episodes": 4, "eval_every_episodes": 2, "eval_episodes": 1,
                "checkpoint_every_episodes": 2, "progress": False},
        "env": {"episode": {"max_steps": 16}},
    },
}
"""Training presets: overrides of the paper's run and environment settings; each algorithm adds
its own section's (`Algorithm.presets`). Each keeps the algorithms' paper hyperparameters except
what the budget forces (network size, buffer, worlds, update ratio)."""


def preset_overrides(name: str) -> dict[str, Any]:
    """Training preset `name` as nested overrides of every section, the algorithms' included."""
    return {**TRAIN_PRESETS[name], **{algorithm.key: dict(algorithm.presets[name])
                                      for algorithm in ALGORITHMS.values() if name in algorithm.presets}}


def merge_nested(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """Nested mappings merged, `extra` winning (both left unchanged)."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = merge_nested(out.get(key, {}), value) if isinstance(value, Mapping) else value
    return out


CONFIG_SUFFIXES = (".yaml", ".yml", ".json")


def check_config_file(path: str | os.PathLike, what: str = "config file") -> Path:
    """Raise a one-line ConfigError unless `path` is a readable, non-empty YAML/JSON text file.

    Names the problem and the fix: missing, a directory, unreadable, binary, or empty (an empty
    file would otherwise mean "all defaults", i.e. the paper's 46k-episode run).
    """
    path = Path(path)
    if path.suffix not in CONFIG_SUFFIXES:
        raise ConfigError(f"{path}: unknown {what} type '{path.suffix}'; allowed: {', '.join(CONFIG_SUFFIXES)}")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what}; check the path") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a {what}") from None
    except PermissionError:
        raise ConfigError(f"{path}: permission denied; make the {what} readable (chmod u+r)") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot be read ({err.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = "\x00"
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text file (binary data); give a YAML or JSON {what}")
    if all(not line.strip() or line.lstrip().startswith("#") for line in text.splitlines()):
        raise ConfigError(f"{path}: is empty; write the settings into it, or name a preset instead")
    return path


def read_config_file(path: str | os.PathLike, what: str = "config file") -> dict[str, Any]:
    """`read_mapping` after `check_config_file`, with one-line errors naming the file."""
    path = check_config_file(path, what)
    try:
        data = read_mapping(path)
    except ConfigError as err:
        raise ConfigError(" ".join(str(err).split())) from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: holds a {type(data).__name__}; expected a mapping of sections")
    return data


def train_config_from_dict(data: Mapping[str, Any]) -> TrainConfig:
    """Strictly build a TrainConfig from nested mappings (unknown keys are refused).

    The config package's strict section parser does the work, for the training sections
    and for ``env``, a nested EnvConfig (a mapping, or an EnvConfig as it is).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"train config: got {type(data).__name__}; expected a mapping")
    classes = train_sections()
    for key in data:
        if key not in classes and key != "env":
            raise unknown_section(key)
    sections: dict[str, Any] = {key: section_from_dict(cls, data[key], f"{key}.")
                                for key, cls in classes.items() if key in data}
    if "env" in data:
        sections["env"] = data["env"] if isinstance(data["env"], EnvConfig) else config_from_dict(data["env"])
    return TrainConfig(**sections)


def train_config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """Plain nested dict (for YAML/JSON) of a TrainConfig: run, each algorithm's section, env."""
    return {"run": config_to_dict(config.run), **{section.section: config_to_dict(section)
                                                  for section in config.sections},
            "env": config_to_dict(config.env)}


def _resolve_env(env: EnvConfig | Mapping[str, Any] | str | os.PathLike) -> EnvConfig | Mapping[str, Any] | str:
    if isinstance(env, (str, os.PathLike)) and Path(env).suffix in CONFIG_SUFFIXES:
        return read_config_file(env, "environment config")
    return env


def resolve_env_config(env: EnvConfig | Mapping[str, Any] | str | os.PathLike, **overrides: Any) -> EnvConfig:
    """`make_config` for an environment given by the user: a file is checked first (missing,
    empty, binary or unreadable files are one-line errors naming the file)."""
    return make_config(_resolve_env(env), **overrides)


def make_train_config(preset: str | os.PathLike | Mapping[str, Any] | None = "paper",
                      env: EnvConfig | Mapping[str, Any] | str | None = None,
                      **overrides: Any) -> TrainConfig:
    """Resolve a TrainConfig from a preset name (or a YAML/JSON file or mapping) and overrides.

    A TrainConfig is sections (run and each algorithm's) plus ``env``, a nested EnvConfig: overrides of
    the training sections are set in the nested mapping and parsed by the config package's
    strict section parser, and ``env__...`` overrides go to `make_config`, the one resolver of
    environment overrides (wind presets, n_uavs, max_cycles and all).

    Args:
        preset: 'paper', 'quick', 'smoke', a path, or a nested mapping.
        env: the environment (an EnvConfig, mapping, env preset name or path) in place of the
            paper's; a training preset's own env overrides (such as smoke's short episodes)
            still apply on top.
        **overrides: ``section=dict(...)`` or ``section__field=value`` for run and the algorithms, and
            ``env__<section>__<field>=value`` (any `make_config` override after ``env__``).

    Raises:
        ConfigError: naming the offending key or field and what is allowed.
    """
    preset_env: Mapping[str, Any] = {}
    if preset is None or (isinstance(preset, str) and preset in TRAIN_PRESETS):
        preset_env = TRAIN_PRESETS[preset or "paper"].get("env", {})
        data = merge_nested(train_config_to_dict(TrainConfig()), preset_overrides(preset or "paper"))
    elif isinstance(preset, Mapping):
        data = train_config_to_dict(train_config_from_dict(preset))
    elif isinstance(preset, (str, os.PathLike)) and Path(preset).suffix in CONFIG_SUFFIXES:
        data = train_config_to_dict(train_config_from_dict(read_config_file(preset, "training config")))
    else:
        raise ConfigError(f"preset: got {str(preset)!r}; allowed: {', '.join(TRAIN_PRESETS)} or a YAML/JSON path")
    env_overrides: dict[str, Any] = {}
    for key, value in overrides.items():
        section, sep, name = key.replace("__", ".").partition(".")
        if section == "env" and sep:
            env_overrides[name] = value
        elif sep:
            data.setdefault(section, {})
            if isinstance(data[section], dict):
                data[section][name] = value
        elif isinstance(value, Mapping) and isinstance(data.get(section), dict):
            data[section] = merge_nested(data[section], value)
        else:
            data[section] = value  # refused below, by name, unless it is a section mapping
    base_env = config_from_dict(data["env"]) if env is None else resolve_env_config(env, **preset_env)
    data["env"] = make_config(base_env, **env_overrides)
    return train_config_from_dict(data)


def save_train_config(config: TrainConfig, path: str | os.PathLike) -> None:
    """Atomically write a TrainConfig as YAML or JSON."""
    write_mapping(train_config_to_dict(config), path)


def load_train_config(path: str | os.PathLike) -> TrainConfig:
    """Load a TrainConfig written by `save_train_config` (one-line errors naming the file)."""
    return train_config_from_dict(read_config_file(path, "training config"))


def flat_config(config: TrainConfig) -> dict[str, Any]:
    """``{"section.field": value}`` of every field (env fields as ``env.section.field``)."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f"{prefix}.{key}" if prefix else key, item)
        else:
            flat[prefix] = value

    walk("", train_config_to_dict(config))
    return flat


def _json_digest(data: Mapping[str, Any]) -> str:
    """SHA-256 of `data`'s canonical JSON."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def config_digest(config: TrainConfig) -> str:
    """SHA-256 of the config's canonical JSON: equal digests, equal configs."""
    return _json_digest(train_config_to_dict(config))


def training_digest(config: TrainConfig) -> str:
    """SHA-256 of what training reads: the config without the hyperparameter sections of the
    algorithms it does not run (a PPO run never reads ``td3.*``). Runs with equal training digests
    train the same; `config_digest` tells configs apart."""
    read = ("run", config.algorithm.key, "env")
    return _json_digest({key: value for key, value in train_config_to_dict(config).items() if key in read})


def config_differences(first: TrainConfig, second: TrainConfig) -> list[str]:
    """The dotted names of the fields in which two configs differ."""
    a, b = flat_config(first), flat_config(second)
    return [name for name in a if a[name] != b.get(name)]
