"""Training configuration: TD3 and PPO hyperparameters (the paper's as defaults) and the run.

Presets share one code path and differ in budget: ``paper`` (46k episodes of 256 steps,
evaluation every 500 episodes), ``quick`` (a real learning run of minutes on 2 CPU cores) and
``smoke`` (seconds, for tests).
"""

from __future__ import annotations

import dataclasses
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
    make_config,
    read_mapping,
    section_from_dict,
    write_mapping,
)
from uav_marl.config.fields import Section, bounded

Precision = Literal["fp32", "bf16"]
"""Arithmetic of the hidden-to-hidden layers in TD3's and PPO's gradient updates (``td3.precision``,
``ppo.precision``)."""


@dataclass(frozen=True)
class TD3Config(Section):
    """TD3 as the paper describes it (SPEC section 7)."""

    section = "td3"
    learning_rate: float = bounded(3e-4, gt=0.0, le=1.0)
    """Adam learning rate of actor and critics."""
    hidden_layers: int = bounded(3, ge=1, le=8)
    """Hidden layers of actor and critics."""
    hidden_units: int = bounded(256, ge=1, le=4096)
    """Units per hidden layer."""
    buffer_size: int = bounded(1_000_000, ge=1, le=100_000_000)
    """Replay buffer capacity (transitions)."""
    batch_size: int = bounded(256, ge=1, le=65536)
    """Minibatch size."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    n_step_returns: int = bounded(1, ge=1, le=256)
    """Rewards summed into each critic target before bootstrapping (1: the paper's TD3; more
    uses SB3's n-step replay buffer, which spreads reward back faster)."""
    tau: float = bounded(0.005, gt=0.0, le=1.0)
    """Polyak coefficient of the target networks."""
    max_grad_norm: float = bounded(1.0, gt=0.0, le=1e6)
    """Gradient-norm clip applied to actor and critic updates."""
    policy_delay: int = bounded(2, ge=1, le=100)
    """Critic updates per actor (and target) update."""
    target_noise: float = bounded(0.2, ge=0.0, le=10.0)
    """Std of the target-policy smoothing noise."""
    target_noise_clip: float = bounded(0.5, ge=0.0, le=10.0)
    """Clip of the target-policy smoothing noise."""
    exploration_start: float = bounded(0.2, ge=0.0, le=10.0)
    """Initial std of the Gaussian exploration noise."""
    exploration_end: float = bounded(0.05, ge=0.0, le=10.0)
    """Final std of the exploration noise."""
    exploration_decay: Literal["linear", "exponential", "constant"] = "linear"
    """Shape of the decay from exploration_start to exploration_end."""
    exploration_decay_fraction: float = bounded(0.5, gt=0.0, le=1.0)
    """Share of the training steps over which the noise decays (then it stays at the end value)."""
    warmup_steps: int = bounded(10_000, ge=0, le=100_000_000)
    """Transitions of warm-up actions (warmup_policy) before learning starts (N_warm)."""
    warmup_policy: Literal["uniform", "aoa_follow"] = "uniform"
    """What acts during the warm-up: SB3's uniform random actions (the paper), or the aoa_follow
    controller on the agents' own observations plus Gaussian noise of std warmup_noise."""
    warmup_noise: float = bounded(0.3, ge=0.0, le=10.0)
    """Std of the noise on the warm-up controller's actions (action units; clipped to the box)."""
    update_to_data: float = bounded(1.0, gt=0.0, le=64.0)
    """Gradient updates per collected transition; on CPU the updates set the wall-clock."""
    precision: Precision = "fp32"
    """Arithmetic of the gradient updates' hidden-to-hidden layers: 'fp32' as SB3; 'bf16' runs those
    matmuls in bfloat16 (AMX / AVX-512 BF16 CPUs) with float32 weights, optimizer state, losses and
    targets, on the flat update (BENCHMARKS.md has the speed, README Results the learning over seeds)."""
    flat_update: bool = False
    """Run the fp32 update with hand-written gradients over flat parameter buffers (FlatTD3Update) instead
    of SB3's train(): bit for bit the same parameters, faster. 'bf16' always runs on it."""
    fused_optimizer: bool = False
    """Adam as torch's fused kernel (one pass over all parameters of a network) instead of its
    per-tensor loop: the same algorithm, rounded differently."""
    flush_denormal: bool = False
    """Treat subnormal floats as zero during the gradient updates (the CPU's FTZ/DAZ modes, only
    there): Adam's first moments of parameters whose gradients stay zero (dead ReLU units) decay
    through the subnormal range, where arithmetic is many times slower. Only those moments change
    (to zero); the parameters stayed bit for bit the same where measured (BENCHMARKS.md)."""


@dataclass(frozen=True)
class PPOConfig(Section):
    """PPO with the paper's settings (SPEC section 7); the rest are SB3's defaults."""

    section = "ppo"
    learning_rate: float = bounded(3e-5, gt=0.0, le=1.0)
    """Adam learning rate."""
    hidden_layers: int = bounded(3, ge=1, le=8)
    """Hidden layers of the policy and value networks."""
    hidden_units: int = bounded(256, ge=1, le=4096)
    """Units per hidden layer."""
    gamma: float = bounded(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    gae_lambda: float = bounded(0.95, ge=0.0, le=1.0)
    """GAE lambda."""
    n_steps: int = bounded(256, ge=1, le=1_000_000)
    """Rollout length per environment before each update (256 = one episode)."""
    batch_size: int = bounded(256, ge=1, le=1_000_000)
    """Minibatch size."""
    n_epochs: int = bounded(10, ge=1, le=1000)
    """Passes over each rollout."""
    clip_range: float = bounded(0.2, gt=0.0, le=10.0)
    """PPO ratio clip."""
    ent_coef: float = bounded(0.0, ge=0.0, le=10.0)
    """Entropy bonus."""
    vf_coef: float = bounded(0.5, ge=0.0, le=10.0)
    """Value-loss weight."""
    max_grad_norm: float = bounded(0.5, gt=0.0, le=1e6)
    """Gradient-norm clip."""
    precision: Precision = "fp32"
    """Arithmetic of the minibatch updates' hidden-to-hidden layers: 'fp32' as SB3; 'bf16' runs those
    matmuls in bfloat16 with float32 weights, optimizer state and losses, on the flat update. It pays
    only on CPUs with bf16 matmul units (AMX, AVX-512 BF16); elsewhere it is slower (BENCHMARKS.md)."""
    flat_update: bool = False
    """Run the fp32 update with hand-written gradients through the MLPs over flat parameter buffers
    (FlatPPOUpdate) instead of SB3's train(): bit for bit the same parameters. 'bf16' always runs on it."""
    fused_optimizer: bool = False
    """Adam as torch's fused kernel (one pass over all parameters) instead of its per-tensor loop: the
    same algorithm, rounded differently."""


@dataclass(frozen=True)
class RunConfig(Section):
    """What to train, for how long, and how it is evaluated and checkpointed."""

    section = "run"
    algo: Annotated[Literal["td3", "ppo"], tyro.conf.arg(aliases=("--algo",))] = "td3"
    """Algorithm."""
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
        if self.vec_env == "supersuit" and self.mode != "shared":
            self.fail("vec_env", "got 'supersuit'; allowed only with run.mode 'shared'")
        if self.vec_env == "dummy" and self.mode != "centralized":
            self.fail("vec_env", "got 'dummy'; allowed only with run.mode 'centralized'")


TRAIN_SECTIONS = {"run": RunConfig, "td3": TD3Config, "ppo": PPOConfig}


@dataclass(frozen=True)
class TrainConfig(Section):
    """A whole training run: run settings, both algorithms' hyperparameters, and the env."""

    run: RunConfig = dataclasses.field(default_factory=RunConfig)
    td3: TD3Config = dataclasses.field(default_factory=TD3Config)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)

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

    def _check(self) -> None:
        if self.run.algo == "td3":
            td3 = self.td3
            if td3.buffer_size < td3.batch_size:
                raise ConfigError(f"td3.buffer_size: got {td3.buffer_size}; allowed: at least td3.batch_size = "
                                  f"{td3.batch_size} (a batch is drawn from the buffer)")
            if td3.warmup_steps >= self.total_steps:
                raise ConfigError(f"td3.warmup_steps: got {td3.warmup_steps}; allowed: fewer than the run's "
                                  f"{self.total_steps} environment steps, or TD3 never learns (lower it or "
                                  "raise run.episodes)")


TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "quick": {
        "run": {"num_worlds": 8, "episodes": 960, "eval_every_episodes": 80, "eval_episodes": 2,
                "checkpoint_every_episodes": 160},
        # The warm-up fills the buffer with aoa_follow's noisy actions instead of uniform ones: better
        # final R_fair over 5 seeds (results/td3_quick_candidates_2, README Results).
        "td3": {"buffer_size": 250_000, "warmup_steps": 8_192, "update_to_data": 0.25,
                "exploration_decay_fraction": 0.6, "warmup_policy": "aoa_follow"},
        "ppo": {"n_steps": 256, "batch_size": 512},
        # The paper's polar heading mapping puts its +-180 deg seam where a tanh actor saturates;
        # on this budget centralized TD3 then parks UAVs on the west edge (see README, Model).
        "env": {"uavs": {"action_mapping": "cartesian"}},
    },
    "smoke": {
        "run": {"num_worlds": 2, "episodes": 4, "eval_every_episodes": 2, "eval_episodes": 1,
                "checkpoint_every_episodes": 2, "progress": False},
        "td3": {"hidden_layers": 2, "hidden_units": 32, "buffer_size": 2_000, "batch_size": 32,
                "warmup_steps": 32},
        "ppo": {"hidden_layers": 2, "hidden_units": 32, "n_steps": 16, "batch_size": 32, "n_epochs": 2},
        "env": {"episode": {"max_steps": 16}},
    },
}
"""Training presets: overrides of the paper's settings. Each keeps the algorithms' paper
hyperparameters except what the budget forces (network size, buffer, worlds, update ratio)."""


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
    sections: dict[str, Any] = dict(data)
    for name, cls in TRAIN_SECTIONS.items():
        if name in sections:
            sections[name] = section_from_dict(cls, sections[name], f"{name}.")
    if "env" in sections and not isinstance(sections["env"], EnvConfig):
        sections["env"] = config_from_dict(sections["env"])
    return section_from_dict(TrainConfig, sections)


def train_config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """Plain nested dict (for YAML/JSON) of a TrainConfig."""
    data = {name: config_to_dict(getattr(config, name)) for name in TRAIN_SECTIONS}
    data["env"] = config_to_dict(config.env)
    return data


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

    A TrainConfig is sections (run, td3, ppo) plus ``env``, a nested EnvConfig: overrides of
    the training sections are set in the nested mapping and parsed by the config package's
    strict section parser, and ``env__...`` overrides go to `make_config`, the one resolver of
    environment overrides (wind presets, n_uavs, max_cycles and all).

    Args:
        preset: 'paper', 'quick', 'smoke', a path, or a nested mapping.
        env: the environment (an EnvConfig, mapping, env preset name or path) in place of the
            paper's; a training preset's own env overrides (such as smoke's short episodes)
            still apply on top.
        **overrides: ``section=dict(...)`` or ``section__field=value`` for run/td3/ppo, and
            ``env__<section>__<field>=value`` (any `make_config` override after ``env__``).

    Raises:
        ConfigError: naming the offending key or field and what is allowed.
    """
    preset_env: Mapping[str, Any] = {}
    if preset is None or (isinstance(preset, str) and preset in TRAIN_PRESETS):
        preset_env = TRAIN_PRESETS[preset or "paper"].get("env", {})
        data = merge_nested(train_config_to_dict(TrainConfig()), TRAIN_PRESETS[preset or "paper"])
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
    data = train_config_to_dict(config)
    for field in dataclasses.fields(config):
        if field.name not in ("run", "env", config.run.algo):
            del data[field.name]
    return _json_digest(data)


def config_differences(first: TrainConfig, second: TrainConfig) -> list[str]:
    """The dotted names of the fields in which two configs differ."""
    a, b = flat_config(first), flat_config(second)
    return [name for name in a if a[name] != b.get(name)]
