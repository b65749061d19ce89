"""Study specifications: arms x seeds of training runs, resolved into ordinary TrainConfigs.

A spec (a YAML/JSON file or a preset name) names a training preset as the base, overrides
applied to every arm, the arms (name -> nested overrides in the layout of a run's
config.yaml), the seeds, and the arm pairs the report compares. Every trial is resolved when
the spec is loaded, so an unknown field fails before anything starts.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from uav_marl.config import ConfigError, UniqueKeyLoader, did_you_mean, unique_pairs
from uav_marl.train.algorithms import ALGORITHMS
from uav_marl.train.config import (
    TrainConfig,
    make_train_config,
    merge_nested,
    train_config_from_dict,
    train_config_to_dict,
)

SPEC_KEYS = ("name", "train_preset", "seeds", "overrides", "arms", "compare")
"""The keys of a study spec (all others are refused)."""

def _four_arms(td3_update_to_data: float, ppo_batch_size: int, n_uavs: int = 3) -> dict[str, dict[str, Any]]:
    """{TD3, PPO} x {centralized, shared} at equal gradient updates per environment episode.

    A shared policy sees one transition per UAV, so at the centralized update-to-data ratio it
    would make `n_uavs` times the updates (and PPO `n_uavs` times the minibatches); dividing the
    ratio (and multiplying PPO's minibatch) by the UAV count evens the budgets.
    """
    return {
        "td3_centralized": {"run": {"algo": "td3", "mode": "centralized"}},
        "td3_shared": {"run": {"algo": "td3", "mode": "shared"},
                       "td3": {"update_to_data": td3_update_to_data / n_uavs}},
        "ppo_centralized": {"run": {"algo": "ppo", "mode": "centralized"}},
        "ppo_shared": {"run": {"algo": "ppo", "mode": "shared"}, "ppo": {"batch_size": ppo_batch_size * n_uavs}},
    }


_COMPARE_4 = [["td3_centralized", "ppo_centralized"], ["td3_shared", "ppo_shared"],
              ["td3_centralized", "td3_shared"], ["ppo_centralized", "ppo_shared"]]

LONG_EPISODES = 10_000
"""The long study's budget: the paper's own claim point (TD3 near 22 within about 10^4 episodes)."""
_LONG_OVERRIDES = {
    # Evaluations every 250 episodes are enough for the curves; a checkpoint at each of them.
    "run": {"episodes": LONG_EPISODES, "eval_every_episodes": 250, "checkpoint_every_episodes": 250},
    # The paper's uniform warm-up: aoa_follow's would hand TD3 a controller's demonstrations that PPO
    # never gets. TD3's update is the flat fp32 one with subnormals flushed: bit for bit SB3's (tested),
    # so the fastest exact path on every CPU. bf16 pays only where the CPU has AMX or AVX-512 BF16; on a
    # Skylake Xeon it ran the long trial at about a tenth of its fp32 speed, and the machines this
    # project gets differ between sessions.
    "td3": {"warmup_policy": "uniform", "flat_update": True, "flush_denormal": True},
}


def _long(arms: Sequence[str], name: str) -> dict[str, Any]:
    four = _four_arms(td3_update_to_data=0.25, ppo_batch_size=512)
    return {"name": name, "train_preset": "quick", "seeds": [0, 1, 2, 3, 4], "overrides": _LONG_OVERRIDES,
            "arms": {arm: four[arm] for arm in arms},
            "compare": [pair for pair in _COMPARE_4 if set(pair) <= set(arms)]}

CTDE_ARMS = ("mappo", "ippo", "maddpg", "masac")
"""BenchMARL's algorithms in the ``marl`` study: each arm is named after its algorithm."""


def _marl() -> dict[str, Any]:
    """BenchMARL's four beside comparison's four arms, at the quick budget; comparison's arms are its
    own configs, so ``--reuse`` of a comparison study copies them and only the CTDE arms train."""
    arms = {**_four_arms(td3_update_to_data=0.25, ppo_batch_size=512),
            **{algo: {"run": {"framework": "benchmarl", "algo": algo, "mode": "shared"}} for algo in CTDE_ARMS}}
    compare = [["mappo", "ippo"], ["mappo", "ppo_shared"], ["ippo", "ppo_shared"], ["maddpg", "td3_shared"],
               ["mappo", "td3_centralized"], ["maddpg", "td3_centralized"], ["masac", "td3_centralized"],
               ["maddpg", "masac"]]
    return {"name": "marl", "train_preset": "quick", "seeds": [0, 1, 2, 3, 4], "overrides": {}, "arms": arms,
            "compare": compare}


STUDY_PRESETS: dict[str, dict[str, Any]] = {
    "comparison": {
        "name": "comparison", "train_preset": "quick", "seeds": [0, 1, 2, 3, 4],
        "overrides": {},  # the env's defaults are the paper's, wind included
        "arms": _four_arms(td3_update_to_data=0.25, ppo_batch_size=512), "compare": _COMPARE_4,
    },
    "paper": {
        "name": "paper", "train_preset": "paper", "seeds": [0, 1, 2, 3, 4],
        "overrides": {},
        "arms": _four_arms(td3_update_to_data=1.0, ppo_batch_size=256), "compare": _COMPARE_4,
    },
    "td3_update": {
        "name": "td3_update", "train_preset": "quick", "seeds": [0, 1, 2, 3, 4],
        "overrides": {"run": {"algo": "td3", "mode": "centralized"}},
        "arms": {"td3_centralized": {},
                 "td3_centralized_bf16": {"td3": {"precision": "bf16", "fused_optimizer": True}}},
        "compare": [["td3_centralized_bf16", "td3_centralized"]],
    },
    "long": _long(["td3_centralized", "ppo_centralized", "td3_shared", "ppo_shared"], "long"),
    "long_centralized": _long(["td3_centralized", "ppo_centralized"], "long_centralized"),
    "marl": _marl(),
    "smoke": {
        "name": "smoke", "train_preset": "smoke", "seeds": [0, 1], "overrides": {},
        "arms": {"td3": {"run": {"algo": "td3"}}, "ppo": {"run": {"algo": "ppo"}}},
        "compare": [["td3", "ppo"]],
    },
}
"""Studies by name. ``comparison``: {TD3, PPO} x {centralized, shared} on the quick budget and
the paper's wind, 5 seeds. ``paper``: the same arms at the paper's 46k-episode budget (hours
per trial on a CPU: launch it on a cluster). ``td3_update``: centralized TD3 at the quick budget
with SB3's fp32 update against the bf16 update with fused Adam, 5 seeds; its fp32 arm is
`comparison`'s td3_centralized, so ``--reuse`` of a comparison study skips retraining it.
``long``: comparison's four arms at the paper's claim point, 10^4 episodes, with the paper's
uniform TD3 warm-up and TD3's exact flat fp32 update (a TD3 trial takes 3-4 h on one core of an AMD
EPYC, the study about 40 trial-hours: results/long/ESTIMATE.md). ``long_centralized``: its
centralized pair, run first; ``long`` then starts with ``--reuse`` of it and trains the shared pair
only. ``marl``: BenchMARL's MAPPO, IPPO, MADDPG and MASAC (parameter-shared actors; centralized
critics but IPPO's) beside comparison's four arms, quick budget, paper wind, 5 seeds; start it with
``--reuse`` of a comparison study so that only the CTDE arms train. ``smoke``: seconds, for tests."""


@dataclass(frozen=True)
class Trial:
    """One training run of a study: an arm at a seed."""

    arm: str
    seed: int
    config: TrainConfig

    @property
    def key(self) -> str:
        """"<arm>/seed_<k>": the trial's name in engine.json (its run directory: `StudyDir.trial_dir`)."""
        return trial_key(self.arm, self.seed)


def trial_key(arm: str, seed: int) -> str:
    """The name of the trial of `arm` at `seed`: "<arm>/seed_<k>"."""
    return f"{arm}/seed_{seed}"


@dataclass(frozen=True)
class StudySpec:
    """A validated study: the grid of arms and seeds and the pairs to compare."""

    name: str
    train_preset: str
    seeds: tuple[int, ...]
    overrides: Mapping[str, Any]
    arms: Mapping[str, Mapping[str, Any]]
    compare: tuple[tuple[str, str], ...]

    def arm_config(self, arm: str, seed: int) -> TrainConfig:
        """The resolved TrainConfig of `arm` at `seed` (progress bars off: the study has one).

        An arm's ``run.framework`` (e.g. ``run: {framework: benchmarl, algo: mappo}``) names the library
        of its algorithm; it is checked against the algorithm's and is not part of the config (the
        algorithm's name says it)."""
        base = train_config_to_dict(make_train_config(self.train_preset))
        data = merge_nested(merge_nested(base, self.overrides), self.arms[arm])
        data = merge_nested(data, {"run": {"seed": seed, "progress": False}})
        framework = data["run"].pop("framework", None)
        try:
            config = train_config_from_dict(data)
            check_framework(framework, config)
        except ConfigError as err:
            raise ConfigError(f"study '{self.name}', arm '{arm}': {err}") from err
        return config

    def grid(self) -> list[tuple[str, int]]:
        """Every (arm, seed), seed by seed (every arm of a seed before the next seed), so that a
        study stopped part-way has all its arms at fewer seeds."""
        return [(arm, seed) for seed in self.seeds for arm in self.arms]

    def trials(self) -> list[Trial]:
        """Every trial of `grid`, its config resolved from the spec now."""
        return [Trial(arm, seed, self.arm_config(arm, seed)) for arm, seed in self.grid()]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "train_preset": self.train_preset, "seeds": list(self.seeds),
                "overrides": dict(self.overrides), "arms": {k: dict(v) for k, v in self.arms.items()},
                "compare": [list(pair) for pair in self.compare]}


def check_framework(framework: Any, config: TrainConfig) -> None:
    """Raise a one-line ConfigError unless `framework` (None: not given) is the library that trains
    ``config.run.algo``."""
    if framework is None:
        return
    frameworks = sorted({algorithm.framework for algorithm in ALGORITHMS.values()})
    if framework not in frameworks:
        raise ConfigError(f"run.framework: got {framework!r}; allowed: {', '.join(map(repr, frameworks))}"
                          f"{did_you_mean(str(framework), frameworks)}")
    if framework != config.algorithm.framework:
        theirs = [name for name, algorithm in ALGORITHMS.items() if algorithm.framework == framework]
        raise ConfigError(f"run.framework: got {framework!r}, but run.algo {config.run.algo!r} is trained by "
                          f"{config.algorithm.framework!r}; {framework!r} trains {', '.join(theirs)}")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def spec_from_dict(data: Mapping[str, Any], source: str = "spec", resolve: bool = True) -> StudySpec:
    """Validate a spec mapping and, with `resolve`, resolve every trial once (so bad fields fail now).

    A started study's trials keep the configs resolved when it started (`StudyDir.trials`), so its
    study.yaml is read with `resolve` off: a preset changed or removed since does not matter.
    """
    _require(isinstance(data, Mapping), f"{source}: got {type(data).__name__}; expected a mapping of "
             f"{', '.join(SPEC_KEYS)}")
    for key in data:
        if key not in SPEC_KEYS:
            raise ConfigError(f"{source}: unknown key '{key}'{did_you_mean(key, SPEC_KEYS)} "
                              f"Valid keys: {', '.join(SPEC_KEYS)}")
    name = data.get("name", Path(source).stem)
    _require(isinstance(name, str) and name.replace("-", "").replace("_", "").isalnum(),
             f"{source}: name: got {name!r}; allowed: letters, digits, '-' and '_'")
    preset = data.get("train_preset", "quick")
    _require(isinstance(preset, str), f"{source}: train_preset: got {preset!r}; allowed: a preset name or a path")
    seeds = data.get("seeds", [0])
    _require(isinstance(seeds, Sequence) and not isinstance(seeds, str)
             and all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**31 for s in seeds),
             f"{source}: seeds: got {seeds!r}; allowed: a list of integers from 0 to 2**31 - 1")
    _require(len(set(seeds)) == len(seeds), f"{source}: seeds: {list(seeds)} lists a seed twice")
    overrides = data.get("overrides") or {}
    _require(isinstance(overrides, Mapping), f"{source}: overrides: got {overrides!r}; expected a nested mapping")
    arms = data.get("arms")
    _require(isinstance(arms, Mapping), f"{source}: arms: got {arms!r}; expected a mapping of arm name -> overrides")
    for arm, arm_overrides in arms.items():
        _require(isinstance(arm, str) and arm.replace("-", "").replace("_", "").isalnum(),
                 f"{source}: arm name {arm!r}; allowed: letters, digits, '-' and '_'")
        _require(isinstance(arm_overrides, Mapping) or arm_overrides is None,
                 f"{source}: arms.{arm}: got {arm_overrides!r}; expected a nested mapping")
    for where, nested in [("overrides", overrides), *((f"arms.{a}", o or {}) for a, o in arms.items())]:
        run = nested.get("run") if isinstance(nested, Mapping) else None
        # Only a seed equal to the study's one seed would not be silently replaced (a whole config as an arm).
        _require(not (isinstance(run, Mapping) and "seed" in run and list(seeds) != [run["seed"]]),
                 f"{source}: {where}.run.seed: a study's seeds come from 'seeds' (it would be ignored); remove it")
    _require(len(arms) > 0 and len(seeds) > 0, f"{source}: the grid is empty ({len(arms)} arms x {len(seeds)} seeds)")
    compare = data.get("compare") or []
    pairs = []
    for pair in compare:
        _require(isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2,
                 f"{source}: compare: got {pair!r}; expected a pair [arm_x, arm_y]")
        for arm in pair:
            _require(arm in arms, f"{source}: compare: unknown arm {arm!r}; arms: {', '.join(arms)}")
        _require(pair[0] != pair[1], f"{source}: compare: {list(pair)} compares an arm with itself")
        pairs.append((str(pair[0]), str(pair[1])))
    _require(len(set(pairs)) == len(pairs), f"{source}: compare: a pair is listed twice")
    spec = StudySpec(name=name, train_preset=preset, seeds=tuple(int(s) for s in seeds), overrides=dict(overrides),
                     arms={arm: dict(o or {}) for arm, o in arms.items()}, compare=tuple(pairs))
    if resolve:
        spec.trials()  # resolves every config: unknown fields and out-of-range values fail here
    return spec


def load_spec(spec: str | os.PathLike | Mapping[str, Any]) -> StudySpec:
    """A spec from a preset name, a YAML/JSON file, or a mapping."""
    if isinstance(spec, Mapping):
        return spec_from_dict(spec)
    if isinstance(spec, str) and spec in STUDY_PRESETS:
        return spec_from_dict(STUDY_PRESETS[spec], source=spec)
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"study spec: {spec!r} is neither a preset ({', '.join(STUDY_PRESETS)}) nor a file")
    return spec_from_dict(read_spec_file(path), source=str(path))




def read_spec_file(path: str | os.PathLike) -> dict[str, Any]:
    """A spec file as a mapping; unlike a plain YAML load, a key given twice is an error."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml", ".json"):
        raise ConfigError(f"{path}: unknown spec file type '{path.suffix}'; allowed: .yaml, .yml, .json")
    try:
        text = path.read_text()
        data = json.loads(text, object_pairs_hook=unique_pairs) if path.suffix == ".json" \
            else yaml.load(text, Loader=UniqueKeyLoader)  # a SafeLoader subclass: no code runs
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
    except (json.JSONDecodeError, yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not a valid spec file: {err}") from err
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the spec file: {err.strerror}") from err
    if data is None:
        raise ConfigError(f"{path}: the spec file is empty; it needs at least 'arms'")
    return data
