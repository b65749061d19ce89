"""TorchRL env steps/s: the native batched env (`uav_marl.torchrl`) against TorchRL's PettingZooWrapper
over one ParallelEnv, the way a TorchRL user would otherwise run the simulator (issue 24).

Every candidate is stepped by TorchRL's own ``step_and_maybe_reset`` with zero actions (no policy),
so episode ends and resets are inside the timing. An env step is one world's transition: a call
of the native env at B worlds makes B of them, a call of the wrapper one. Candidates run in turns
within every repeat (`interleaved_seconds`); the ratios are medians of the per-repeat ratios.
"""

from __future__ import annotations

import os
import statistics
from collections.abc import Callable
from typing import Any

from uav_marl.bench.timing import interleaved_seconds, machine_description, median_ratio
from uav_marl.bench.writer import write_benchmarks
from uav_marl.env import parallel_env
from uav_marl.tables import markdown_table

try:  # the torchrl extra
    import tensordict
    import torchrl
    from torchrl.envs import EnvBase, PettingZooWrapper

    from uav_marl.torchrl import UAVTorchRLEnv
except ImportError:  # pragma: no cover - depends on the installation
    torchrl = None

WRAPPER = "PettingZooWrapper(parallel_env())"


def _stepper(env: EnvBase) -> Callable[[], None]:
    """One ``step_and_maybe_reset`` of `env` with zero actions per call."""
    zeros = env.full_action_spec.zero()
    carried = {"td": env.reset()}

    def step() -> None:
        _, carried["td"] = env.step_and_maybe_reset(carried["td"].update(zeros))

    return step


def torchrl_env_rates(num_worlds: int = 64, repeats: int = 5, min_seconds: float = 0.5) -> list[dict[str, Any]]:
    """Env steps/s of the native env at `num_worlds` worlds (both seedings) and of the wrapper.

    Raises:
        RuntimeError: without the torchrl extra.
    """
    if torchrl is None:
        raise RuntimeError("the TorchRL benchmark needs the torchrl extra: "
                           "pip install -c constraints.txt -e '.[torchrl]'")
    worlds = {WRAPPER: 1}
    envs: dict[str, EnvBase] = {WRAPPER: PettingZooWrapper(parallel_env())}
    for seeding in ("batch", "per_world"):
        label = f"UAVTorchRLEnv(num_worlds={num_worlds}, seeding={seeding!r})"
        envs[label] = UAVTorchRLEnv(num_worlds=num_worlds, seeding=seeding, seed=0)
        worlds[label] = num_worlds
    samples = interleaved_seconds({name: _stepper(env) for name, env in envs.items()}, repeats, min_seconds)
    return [{"env": name, "worlds per call": worlds[name],
             "env steps/s": worlds[name] / statistics.median(seconds),
             "x wrapper": worlds[name] * median_ratio(samples[WRAPPER], seconds)}
            for name, seconds in samples.items()]


def run_torchrl_env(out: str | os.PathLike = "BENCHMARKS.md", num_worlds: int = 64, repeats: int = 5,
                    min_seconds: float = 0.5) -> str:
    """Measure `torchrl_env_rates` and write the 'torchrl-env' block of `out`; returns it."""
    rows = torchrl_env_rates(num_worlds, repeats, min_seconds)
    body = "\n\n".join([
        f"Machine: {machine_description()}; torchrl {torchrl.__version__}, tensordict {tensordict.__version__}",
        f"The paper's config (i.i.d. fading), zero actions through TorchRL's `step_and_maybe_reset` (resets "
        f"included); env steps/s counts world transitions; medians of {repeats} interleaved repeats of at least "
        f"{min_seconds:g} s each (the ratios: medians of the per-repeat ratios); load average "
        f"{os.getloadavg()[0]:.1f} after the run. Target (issue 24): 20x the wrapper at B = {num_worlds}.",
        markdown_table(rows),
    ])
    write_benchmarks(out, body, block="torchrl-env")
    return body
