"""Where a TD3 training trial's wall-clock goes, by part of the loop (issue 23).

`td3_loop_profile` trains one quick-preset TD3 trial, shortened to a given number of episodes,
through the `Trainer` (the run `uav-marl train` makes, evaluations and checkpoints at the
preset's cadence) with a clock around each part: the environment step, acting (the actor's
forward and what surrounds it), the replay buffer's add and sample, the gradient update,
evaluation, checkpoints and logging. A part's time excludes the parts it calls (the replay
sample is taken out of the update, the replay buffer's file out of the checkpoint), and the time
in no part is the rest of the loop (SB3's and the trainer's own Python), so the parts add up to
the trial's wall-clock. Time before the first gradient update is the warm-up (no update, and
acting is the warm-up policy's), reported apart: the rates are those of the learning phase.

After the trial, `loop_against_update` sets the loop's update rate against the update's alone,
in turns on the same model: the update-only rate under the same load and in the same state.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecMonitor
from stable_baselines3.td3.policies import Actor

from uav_marl.bench.timing import machine_description, median_ratio
from uav_marl.bench.writer import write_benchmarks
from uav_marl.tables import markdown_table
from uav_marl.train import checkpoint
from uav_marl.train.algorithms.td3_model import PaperTD3
from uav_marl.train.config import TrainConfig, make_train_config
from uav_marl.train.flat_update import FlatTD3Update
from uav_marl.train.learners import EpisodeRecorder
from uav_marl.train.metrics_log import MetricsLog
from uav_marl.train.runner import Trainer

FAST_TD3 = {"td3__precision": "bf16", "td3__fused_optimizer": True, "td3__flush_denormal": True}
"""The fast update path (flat bf16 update, fused Adam, subnormals flushed)."""

WARMUP, LEARNING = "warm-up", "learning"
UPDATE = "update: the rest of train() (checks, smoothing noise, targets' factors, losses)"
GRADIENTS = "update: gradient steps (flat update)"
SAMPLE = "update: replay sample"
REST = "rest: the trainer"


@dataclass(frozen=True)
class Part:
    """A timed part of the loop: the attribute `name` of `owner` (a class or module), wrapped.

    An inherited method is wrapped on `owner` itself, so that only `owner`'s instances are timed.
    A `whole` part keeps the time of the parts it calls.
    """

    label: str
    owner: Any
    name: str
    whole: bool = False


PARTS = (
    Part("environment step", VecMonitor, "step"),
    Part("acting: actor forward", Actor, "forward"),
    Part("acting: actor forward", PaperTD3, "actor_output"),
    Part("acting: the rest (predict, noise, scaling)", PaperTD3, "_sample_action"),
    Part("replay add", ReplayBuffer, "add"),
    Part("store transition: the rest (SB3)", PaperTD3, "_store_transition"),
    Part(SAMPLE, ReplayBuffer, "sample"),
    Part(GRADIENTS, FlatTD3Update, "critic_step"),
    Part(GRADIENTS, FlatTD3Update, "actor_step"),
    Part(GRADIENTS, FlatTD3Update, "polyak"),
    Part(UPDATE, PaperTD3, "train"),
    Part("evaluation (all of it)", Trainer, "evaluate", whole=True),
    Part("checkpoints: replay buffer file", checkpoint, "_save_replay_buffer"),
    Part("checkpoints and final model: model.zip", PaperTD3, "save"),
    Part("checkpoints: the rest (state, metrics copies, checksums)", Trainer, "checkpoint"),
    Part("logging: episode rows (callback)", EpisodeRecorder, "_on_step"),
    Part("logging: CSV and TensorBoard", MetricsLog, "add"),
    Part("rest: SB3's collect_rollouts", PaperTD3, "collect_rollouts"),
    Part("rest: SB3's learn (a call per chunk)", PaperTD3, "learn"),
)
"""The parts `td3_loop_profile` times, in the order of its table (a label may name several
attributes, and an attribute the code does not have is left out); what no part covers is `REST`."""

UPDATE_PARTS = (UPDATE, GRADIENTS, SAMPLE)
"""What the update-only rate times (``model.train``)."""


class PartClock:
    """Wall-clock and thread CPU seconds, and calls, per (phase, part); a part's time excludes the
    parts it calls, except for a `whole` part's.

    The phase is the warm-up until the first call of the update, then learning; `learner` is the
    model whose update ran. The clock costs a few microseconds per timed call (the thread's CPU
    clock is a system call here), charged to the parts.
    """

    def __init__(self) -> None:
        self.wall: dict[tuple[str, str], float] = collections.defaultdict(float)
        self.cpu: dict[tuple[str, str], float] = collections.defaultdict(float)
        self.calls: collections.Counter[tuple[str, str]] = collections.Counter()
        self.phase = WARMUP
        self.learner: Any = None
        self.stack = [REST]
        self.whole_depth = 0
        self.last_wall, self.last_cpu = time.perf_counter(), time.thread_time()

    def charge(self) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        key = self.phase, self.stack[-1]
        self.wall[key] += wall - self.last_wall
        self.cpu[key] += cpu - self.last_cpu
        self.last_wall, self.last_cpu = wall, cpu

    def wrap(self, part: Part, fn: Callable[..., Any]) -> Callable[..., Any]:
        """`fn` with its calls charged to `part`."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.whole_depth:
                return fn(*args, **kwargs)
            self.charge()
            if part.label == UPDATE and self.learner is None:
                self.phase, self.learner = LEARNING, args[0]
            self.stack.append(part.label)
            self.whole_depth += part.whole
            self.calls[self.phase, part.label] += 1
            try:
                return fn(*args, **kwargs)
            finally:
                self.charge()
                self.stack.pop()
                self.whole_depth -= part.whole

        return timed

    def stop(self) -> None:
        """Charge the time since the last call to the part running now."""
        self.charge()


@contextlib.contextmanager
def instrumented(clock: PartClock, parts: tuple[Part, ...] = PARTS) -> Iterator[None]:
    """Wrap every part's attribute with `clock` inside the block, then put the originals back."""
    missing = object()
    parts = tuple(part for part in parts if hasattr(part.owner, part.name))
    saved = [(part, part.owner.__dict__.get(part.name, missing)) for part in parts]
    try:
        for part in parts:
            setattr(part.owner, part.name, clock.wrap(part, getattr(part.owner, part.name)))
        yield
    finally:
        for part, original in saved:
            if original is missing:
                delattr(part.owner, part.name)
            else:
                setattr(part.owner, part.name, original)


def profile_config(episodes: int, seed: int = 0, overrides: Mapping[str, Any] | None = None,
                   preset: str = "quick") -> TrainConfig:
    """The preset's centralized TD3 on the fast update path, shortened to `episodes`."""
    return make_train_config(preset, run__algo="td3", run__mode="centralized", run__episodes=episodes,
                             run__seed=seed, run__progress=False, **{**FAST_TD3, **(overrides or {})})


def loop_against_update(model: PaperTD3, vector_steps: int = 64, repeats: int = 5) -> dict[str, float]:
    """The loop's update rate against the update's alone, in turns on `model` (after its trial).

    Each repeat trains on for `vector_steps` vector steps through ``learn`` (acting, the
    environment, the replay buffer and the updates; no evaluation, checkpoint or metrics file),
    then makes as many updates alone in one ``train`` call, as the update-only benchmark does,
    each on the thread's CPU clock: the ratio of the two is the loop's share of the update's rate
    under the same load and in the same state of training.

    Returns:
        {"loop updates/s", "update alone updates/s"} (medians over repeats) and "loop / update
        alone" (the median of the per-repeat ratios).
    """
    loop, alone = [], []
    for _ in range(repeats):
        updates, start = model.gradient_updates, time.thread_time()
        model.learn(vector_steps * model.n_envs, reset_num_timesteps=False, progress_bar=False)
        loop.append(time.thread_time() - start)
        updates = model.gradient_updates - updates
        start = time.thread_time()
        model.train(gradient_steps=updates, batch_size=model.batch_size)
        alone.append(time.thread_time() - start)
    return {"loop updates/s": updates / statistics.median(loop), "update alone updates/s":
            updates / statistics.median(alone), "loop / update alone": median_ratio(alone, loop)}


def td3_loop_profile(episodes: int = 160, seed: int = 0, overrides: Mapping[str, Any] | None = None,
                     run_dir: str | os.PathLike | None = None, vector_steps: int = 64, repeats: int = 5,
                     preset: str = "quick") -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Profile one shortened TD3 trial (`profile_config`, the quick preset's unless told) by part.

    Args:
        episodes: the trial's training episodes (more than the warm-up's 32).
        overrides: further training-config overrides (``section__field=value``).
        run_dir: where the run is written (None: a temporary folder, removed after).
        vector_steps, repeats: `loop_against_update` after the trial.

    Returns:
        (rows, summary): a row per part (calls, seconds and share of the learning phase, ms per
        call, warm-up seconds), and the totals with the loop's updates/s against the update's.
    """
    config = profile_config(episodes, seed, overrides, preset)
    clock = PartClock()
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, Path(run_dir) if run_dir is not None else Path(tmp) / "run", command="td3-loop")
        wall_total, cpu_total = time.perf_counter(), time.process_time()
        with instrumented(clock):
            trainer.train()
        clock.stop()
        wall_total, cpu_total = time.perf_counter() - wall_total, time.process_time() - cpu_total
        if clock.learner is None:
            raise ValueError(f"td3_loop_profile: {episodes} episodes end within the warm-up; give more")
        updates_done = clock.learner.gradient_updates
        against = loop_against_update(clock.learner, vector_steps, repeats)
    learning = {kind: sum(t for (phase, _), t in times.items() if phase == LEARNING)
                for kind, times in (("wall", clock.wall), ("cpu", clock.cpu))}
    rows = []
    for label in dict.fromkeys([part.label for part in PARTS] + [REST]):
        wall, cpu, calls = (clock.wall.get((LEARNING, label), 0.0), clock.cpu.get((LEARNING, label), 0.0),
                            clock.calls.get((LEARNING, label), 0))
        rows.append({"part": label, "calls": calls, "wall s": wall, "% of wall": 100 * wall / learning["wall"],
                     "CPU s": cpu, "% of CPU": 100 * cpu / learning["cpu"],
                     "CPU ms per call": 1e3 * cpu / calls if calls else float("nan"),
                     "warm-up wall s": clock.wall.get((WARMUP, label), 0.0)})
    update = {kind: sum(times[LEARNING, label] for label in UPDATE_PARTS)
              for kind, times in (("wall", clock.wall), ("cpu", clock.cpu))}
    summary = {"episodes": episodes, "updates": updates_done, "wall s": wall_total,
               "CPU / wall": cpu_total / wall_total,
               "warm-up wall s": wall_total - learning["wall"], "learning wall s": learning["wall"],
               "loop updates/s (wall)": updates_done / learning["wall"],
               "update share of the loop (wall)": update["wall"] / learning["wall"],
               "update share of the loop (CPU)": update["cpu"] / learning["cpu"],
               **{f"{key}, in turns (CPU)": value for key, value in against.items()}}
    return rows, summary


def update_path(config: TrainConfig) -> str:
    """The TD3 update path of `config` in words (precision, flat update, fused Adam, flushed subnormals)."""
    td3 = config.td3
    flat = td3.precision != "fp32" or td3.flat_update
    words = [f"{td3.precision} {'flat' if flat else 'SB3'} update"]
    words += ["fused Adam"] * td3.fused_optimizer + ["subnormals flushed"] * td3.flush_denormal
    return ", ".join(words)


def td3_loop_body(rows: list[dict[str, Any]], summary: dict[str, Any], config: TrainConfig,
                  vector_steps: int = 64, repeats: int = 5) -> str:
    """The 'td3-loop' block for a profile (`td3_loop_profile`'s rows and summary) of `config`."""
    run = config.run
    return "\n\n".join([
        f"Machine: {machine_description()}",
        f"One centralized TD3 trial ({update_path(config)}), seed {run.seed}, shortened to {run.episodes} episodes "
        f"(evaluations every {run.eval_every_episodes} and checkpoints every {run.checkpoint_every_episodes}). Time "
        "by part, each part without the parts it calls, wall-clock and the thread's CPU time; the learning phase "
        "is everything from the first gradient update on. In turns: after the trial, its model trains on for "
        f"{vector_steps} vector steps through SB3's learn (no evaluation or checkpoint), then makes as many updates "
        f"alone, {repeats} times (medians; the ratio: the median of the per-repeat ratios).",
        markdown_table(rows),
        markdown_table([summary]),
    ])


def run_td3_loop(out: str | os.PathLike = "BENCHMARKS.md", episodes: int = 160, seed: int = 0,
                 overrides: Mapping[str, Any] | None = None, preset: str = "quick", vector_steps: int = 64,
                 repeats: int = 5) -> str:
    """Measure `td3_loop_profile` and write the 'td3-loop' block of `out`; returns it."""
    rows, summary = td3_loop_profile(episodes, seed, overrides, vector_steps=vector_steps, repeats=repeats,
                                     preset=preset)
    body = td3_loop_body(rows, summary, profile_config(episodes, seed, overrides, preset), vector_steps, repeats)
    write_benchmarks(out, body, block="td3-loop")
    return body
