"""Benchmarks: medians of repeated timings, written into the generated blocks of BENCHMARKS.md.

Split by concern:

- `timing`: the harness (`seconds_per_call`, `interleaved_seconds`, `machine_description`);
- `simulator`: the core step by stage (through `World.stage_calls`), memory, the ParallelEnv
  against mpe2, the native VecEnv against SuperSuit;
- `plain_td3`: `PlainTD3`, the plain-torch TD3 update loop our TD3 is timed against;
- `accelerator`: TD3 and PPO updates on a GPU against one CPU core, eager, in a CUDA graph and
  with K seeds stacked (`StackedTD3`); it runs as a script on a machine with torch alone;
- `training`: TD3 update rate and training throughput;
- `time_to_target`: minutes and steps until a run reaches 95% of hover_oracle's R_fair;
- `td3_update`: TD3 gradient updates/s of plain SB3 against our fp32 and bf16 update paths;
- `ppo_update`: PPO training transitions/s of SB3's PPO against our flat fp32 and bf16 paths;
- `td3_loop`: where a TD3 trial's wall-clock goes, by part of its loop, against its update alone;
- `study_overhead`: the study engine's overhead per trial against ``uav-marl train``;
- `torchrl_env`: TorchRL env steps/s of the native batched env against TorchRL's PettingZooWrapper;
- `writer`: the BENCHMARKS.md blocks (`markers`, `write_benchmarks`); `suite`: `run_suite`.

Tables come from `uav_marl.tables.markdown_table`. ``uav-marl bench`` runs `run_suite` (or, by
option, `run_time_to_target`, `run_td3_update`, `run_ppo_update`, `run_td3_loop`,
`run_study_overhead`, `run_torchrl_env`, `run_accelerator`, each imported from its module when it runs);
benchmarks/run_benchmarks.py is the same.
"""

from uav_marl.bench.plain_td3 import PlainTD3, plain_td3_seconds
from uav_marl.bench.simulator import core_memory, core_step_cost, parallel_env_vs_mpe, vec_envs
from uav_marl.bench.suite import run_suite
from uav_marl.bench.time_to_target import (
    GENTLE_SIGMOID,
    TIME_TO_TARGET_RUNS,
    run_settings,
    run_time_to_target,
    time_to_target,
)
from uav_marl.bench.timing import interleaved_seconds, machine_description, median_ratio, seconds_per_call
from uav_marl.bench.training import td3_update_rate, training_throughput
from uav_marl.bench.writer import markers, write_benchmarks
from uav_marl.tables import markdown_table

__all__ = [
    "GENTLE_SIGMOID", "TIME_TO_TARGET_RUNS", "PlainTD3", "core_memory", "core_step_cost",
    "interleaved_seconds", "machine_description", "markdown_table", "markers", "median_ratio",
    "parallel_env_vs_mpe", "plain_td3_seconds", "run_settings", "run_suite", "run_time_to_target",
    "seconds_per_call", "td3_update_rate", "time_to_target", "training_throughput", "vec_envs",
    "write_benchmarks",
]
