"""A trained SB3 model cut down to what its deterministic action reads: the file an archive keeps.

A finished run's ``final_model.zip`` holds everything training needs (for TD3: the actor, the
twin critics, both target networks and two Adam states; 6.9 MB at 3 x 256), but evaluating,
animating or analysing the policy needs only the parameters its action is computed from
(`Algorithm.acting_parameters`; TD3's actor, PPO's policy network: about 0.6 MB). `write_acting_policy`
writes those into a zip of two entries:

- ``acting_policy.json``: the format, the algorithm, the environment steps and gradient updates
  the model had made (and SB3's update counter behind them), and the checksum of the model it was
  cut from (``trained_sha256``);
- ``policy.pth``: the parameters (``torch.save`` of a state dict), read back with
  ``torch.load(weights_only=True)``: nothing in the file is unpickled.

`load_acting_policy` builds the run's model from its config (`checkpoint.template_model`, as
`checkpoint.load_model` builds its template) and loads these parameters into it; its other
parameters stay freshly initialised and are never used by ``predict(deterministic=True)``, so it
acts exactly as the trained model.
"""

from __future__ import annotations

import io
import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm

from uav_marl.train.checkpoint import template_model
from uav_marl.train.config import TrainConfig
from uav_marl.train.rundir import CheckpointError

INFO_ENTRY = "acting_policy.json"
WEIGHTS_ENTRY = "policy.pth"
FORMAT = 1
COUNTS = ("env_steps", "gradient_updates", "sb3_n_updates")
"""The info's counts (non-negative integers)."""
_FIXED_TIME = (1980, 1, 1, 0, 0, 0)  # entries without timestamps: the same policy gives the same bytes


def is_acting_policy(path: Path, data: bytes | None = None) -> bool:
    """Whether the zip at `path` (`data`: its bytes) is one `write_acting_policy` wrote."""
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as archive:
            return INFO_ENTRY in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def acting_state(model: BaseAlgorithm, config: TrainConfig) -> dict[str, torch.Tensor]:
    """The entries of `model`'s policy state dict that its action reads (`Algorithm.acting_parameters`)."""
    prefixes = config.algorithm.acting_parameters
    return {key: value for key, value in model.policy.state_dict().items() if key.startswith(prefixes)}


def write_acting_policy(model: BaseAlgorithm, config: TrainConfig, trained_sha256: str) -> bytes:
    """The acting-policy file of `model` (cut from the model file whose checksum is `trained_sha256`)."""
    if not config.algorithm.acting_parameters:
        raise ValueError(f"{config.run.algo}: names no acting parameters; keep its model whole")
    info = {"format": FORMAT, "algo": config.run.algo, "env_steps": int(model.num_timesteps),
            "gradient_updates": config.algorithm.gradient_updates(model, config),
            "sb3_n_updates": int(model._n_updates), "trained_sha256": trained_sha256}
    weights = io.BytesIO()
    torch.save(acting_state(model, config), weights)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, payload in ((INFO_ENTRY, json.dumps(info, indent=2, sort_keys=True).encode()),
                              (WEIGHTS_ENTRY, weights.getvalue())):
            archive.writestr(zipfile.ZipInfo(name, _FIXED_TIME), payload, zipfile.ZIP_DEFLATED)
    return out.getvalue()


def _read(path: Path, data: bytes | None = None) -> tuple[dict[str, Any], bytes | None]:
    """`acting_policy.json` (checked) and the weights' bytes (None: missing) of the file at `path`
    (`data`: its bytes), read in one pass."""
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as archive:
            info = json.loads(archive.read(INFO_ENTRY).decode())
            weights = archive.read(WEIGHTS_ENTRY) if WEIGHTS_ENTRY in archive.namelist() else None
    except (zipfile.BadZipFile, KeyError, OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: not an acting-policy file ({err})") from err
    if not isinstance(info, dict):
        raise CheckpointError(f"{path}: not an acting-policy file")
    if info.get("format") != FORMAT:
        raise CheckpointError(f"{path}: an acting-policy file of another format ({info.get('format')!r}, "
                              f"this uav-marl reads {FORMAT})")
    bad = [key for key in COUNTS if not isinstance(info.get(key), int) or info[key] < 0]
    if bad or not isinstance(info.get("algo"), str):
        raise CheckpointError(f"{path}: not an acting-policy file this project wrote (its {', '.join(bad) or 'algo'} "
                              "missing or not a count)")
    return info, weights


def load_acting_policy(path: Path, config: TrainConfig, data: bytes | None = None) -> BaseAlgorithm:
    """A model of `config` that acts as the one the file at `path` (`data`: its bytes) was cut from
    (for prediction only: its critics and optimizers are not the trained ones)."""
    info, weights = _read(path, data)
    if info["algo"] != config.run.algo:
        raise CheckpointError(f"{path}: the acting policy of a {info['algo']!r} model, not of this run's "
                              f"{config.run.algo!r}")
    if weights is None:
        raise CheckpointError(f"{path}: not an acting-policy file (no {WEIGHTS_ENTRY})")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except Exception as err:  # torch's weights-only unpickler raises several types on foreign bytes
        raise CheckpointError(f"{path}: its parameters are not plain tensors ({type(err).__name__}); "
                              "nothing in it is loaded") from None
    model = template_model(config.algorithm.prediction_config(config))
    expected = acting_state(model, config)
    if not isinstance(state, dict) or set(state) != set(expected):
        raise CheckpointError(f"{path}: holds other parameters than a {config.run.algo} policy of this run acts "
                              f"with (expected {sorted(expected)})")
    try:
        model.policy.load_state_dict(state, strict=False)
    except RuntimeError as err:  # shapes of another network size
        detail = (str(err).splitlines() or [""])[-1].strip()
        raise CheckpointError(f"{path}: does not fit this run's {config.run.algo} network ({detail})") from None
    model.num_timesteps = int(info["env_steps"])
    model._n_updates = int(info["sb3_n_updates"])  # what `Algorithm.gradient_updates` counts from
    config.algorithm.loaded(model)
    return model
