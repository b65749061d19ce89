"""The benchmark suite runs at smoke size and writes its report blocks; no speed is asserted."""

from __future__ import annotations

import pytest

from uav_marl.bench import markers, run_settings, run_suite, run_time_to_target, seconds_per_call
from uav_marl.train.config import make_train_config

pytestmark = pytest.mark.slow


def test_suite_writes_every_section_and_keeps_the_prose(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    out.write_text("# Benchmarks\n\nHand-written notes.\n")
    body = run_suite(out, quick=True)
    text = out.read_text()
    assert text.startswith("# Benchmarks\n\nHand-written notes.\n")
    start, end = markers("suite")
    assert text.count(start) == 1 and text.index(start) < text.index(end)
    for heading, columns in {
        "### Core step cost": ("step (us)", "agent-steps/s", "mobility (us)", "channel (us)", "fading (us)",
                               "metrics (us)", "aoa (us)", "observation (us)"),
        "### Core memory": ("peak memory (MiB)",),
        "### ParallelEnv against mpe2 simple_spread_v3": ("steps/s", "x simple_spread"),
        "### Native batched VecEnv against the SuperSuit path": ("native agent-steps/s", "native / SuperSuit"),
        "### TD3 gradient updates": ("our updates/s", "plain torch updates/s", "ratio"),
        "### Training throughput": ("transitions/s", "episodes/min"),
    }.items():
        assert heading in body
        section = body.split(heading, 1)[1].split("###", 1)[0]
        assert all(f"| {c} |" in section or f" {c} |" in section for c in columns), heading
    assert body.startswith("Machine: ")
    run_suite(out, quick=True)  # a second run replaces the block instead of adding one
    assert out.read_text().count(start) == 1


def test_time_to_target_smoke(tmp_path):
    out = tmp_path / "BENCHMARKS.md"
    body = run_time_to_target(out, tmp_path / "runs", runs={"TD3 smoke": {"run__algo": "td3"}},
                              limit_minutes=0.0, workers=1, preset="smoke")
    assert "| TD3 smoke |" in body and "no (limit 0 min)" in body
    assert markers("time-to-target")[0] in out.read_text()


def test_td3_update_benchmark_times_every_path(tmp_path):
    from uav_marl.bench.td3_update import PLAIN, PLAIN_FLUSHED, VARIANTS, run_td3_update

    out = tmp_path / "BENCHMARKS.md"
    body = run_td3_update(out, updates=2, repeats=1, warmup=512, settle=2)
    for label in (PLAIN, PLAIN_FLUSHED, *VARIANTS):
        assert f"| {label} |" in body
    assert "| update | updates/s | x plain SB3 |" in body and markers("td3-update")[0] in out.read_text()


def test_run_settings_name_what_differs_from_the_preset():
    quick = make_train_config("quick", run__algo="td3")
    assert run_settings(quick) == ("8 worlds, 3x256, UTD 0.25, batch 256, actions cartesian, reward sigmoid, "
                                   "aoa_follow warm-up")
    varied = make_train_config("quick", run__algo="td3", td3__n_step_returns=3, env__reward__slope=0.1,
                               env__reward__midpoint=10.0, env__uavs__action_mapping="disc",
                               td3__warmup_policy="uniform")
    assert run_settings(varied).endswith("actions disc, reward sigmoid (slope 0.1, midpoint 10), 3-step returns")
    assert "n_steps 256, batch 512" in run_settings(make_train_config("quick", run__algo="ppo"))
    assert run_settings(make_train_config("quick", run__torch_threads=2)).endswith(", 2 torch threads")


def test_seconds_per_call_is_a_median_of_repeats():
    calls = []
    assert seconds_per_call(lambda: calls.append(1), repeats=3, min_seconds=0.01) > 0
    assert len(calls) > 3
