"""The timing harness: medians of repeated timings, each repeat long enough to swamp timer noise."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import stable_baselines3
import torch

from uav_marl.provenance import cpu_model


def _calls_per_repeat(fn: Callable[[], Any], min_seconds: float) -> int:
    fn()
    calls, start = 0, time.perf_counter()
    while calls == 0 or time.perf_counter() - start < min_seconds / 4:
        fn()
        calls += 1
    return max(1, round(min_seconds * calls / (time.perf_counter() - start)))


def _timed(fn: Callable[[], Any], calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls


def seconds_per_call(fn: Callable[[], Any], repeats: int = 5, min_seconds: float = 0.2) -> float:
    """Median over `repeats` of the mean time of one call, each repeat lasting >= min_seconds."""
    calls = _calls_per_repeat(fn, min_seconds)
    return statistics.median(_timed(fn, calls) for _ in range(repeats))


def interleaved_seconds(fns: dict[str, Callable[[], Any]], repeats: int = 5,
                        min_seconds: float = 0.2) -> dict[str, list[float]]:
    """Seconds per call of each candidate, measured in turns within every repeat, so that a
    burst of machine noise hits the candidates alike; returns the per-repeat samples."""
    calls = {name: _calls_per_repeat(fn, min_seconds) for name, fn in fns.items()}
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(_timed(fn, calls[name]))
    return samples


def median_ratio(numerator: list[float], denominator: list[float]) -> float:
    """Median of the per-repeat ratios of two interleaved sample lists."""
    return statistics.median(n / d for n, d in zip(numerator, denominator, strict=True))


def machine_description() -> str:
    """CPU, core count and the versions that matter for these numbers."""
    return (f"{cpu_model()}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}, "
            f"torch {torch.__version__} ({torch.get_num_threads()} intra-op threads), "
            f"gymnasium {gymnasium.__version__}, pettingzoo {pettingzoo.__version__}, "
            f"stable-baselines3 {stable_baselines3.__version__}")
