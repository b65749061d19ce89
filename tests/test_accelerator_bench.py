"""The accelerator benchmark's stacked TD3 is K plain TD3 updates side by side, and the script runs."""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from uav_marl.bench.accelerator import StackedTD3, main
from uav_marl.bench.plain_td3 import PlainTD3

HIDDEN = (32, 32)
OBS, ACT, BATCH, SEEDS = 5, 2, 16, 3


def linears(net: nn.Sequential) -> list[nn.Linear]:
    return [m for m in net if isinstance(m, nn.Linear)]


def load(stacked: list[torch.Tensor], row: int, net: nn.Sequential) -> None:
    with torch.no_grad():
        for i, layer in enumerate(linears(net)):
            stacked[2 * i][row] = layer.weight.T
            stacked[2 * i + 1][row, 0] = layer.bias


def same(stacked: list[torch.Tensor], row: int, net: nn.Sequential) -> bool:
    return all(torch.allclose(stacked[2 * i][row], layer.weight.T, atol=1e-6)
               and torch.allclose(stacked[2 * i + 1][row, 0], layer.bias, atol=1e-6)
               for i, layer in enumerate(linears(net)))


def test_stacked_td3_is_independent_plain_td3_updates():
    torch.manual_seed(0)
    # Clipping at 50: the scaled-up seed's gradients are clipped, the others' stay below (so a
    # clipping over all seeds together would shrink theirs). No smoothing noise: its draws differ.
    plains = [PlainTD3(OBS, ACT, HIDDEN, noise=0.0, max_grad_norm=50.0) for _ in range(SEEDS)]
    stacked = StackedTD3(SEEDS, OBS, ACT, HIDDEN, "cpu", noise=0.0, max_grad_norm=50.0)
    for k, plain in enumerate(plains):
        load(stacked.actor, k, plain.actor)
        for j, critic in enumerate(plain.critics):
            load(stacked.critics, 2 * k + j, critic)
    stacked.sync_targets()
    for _ in range(3):  # actor and targets on the first and third, critics only on the second
        batch = [torch.randn(SEEDS, BATCH, OBS), torch.rand(SEEDS, BATCH, ACT) * 2 - 1, torch.randn(SEEDS, BATCH, 1),
                 torch.randn(SEEDS, BATCH, OBS), (torch.rand(SEEDS, BATCH, 1) < 0.1).float()]
        batch[2][1] *= 1000  # one seed's large TD errors: its gradients are clipped, the others' not
        stacked.update(*batch)
        norms = [torch.cat([p.grad.reshape(SEEDS, -1) for p in stacked.critics], 1).norm(dim=1)]
        assert norms[0][1] == pytest.approx(50.0, rel=1e-4) and (norms[0][[0, 2]] < 50.0).all()
        for k, plain in enumerate(plains):
            plain.update(*(field[k] for field in batch))
    for k, plain in enumerate(plains):
        assert same(stacked.actor, k, plain.actor) and same(stacked.actor_target, k, plain.actor_target)
        for j in range(2):
            assert same(stacked.critics, 2 * k + j, plain.critics[j])
            assert same(stacked.critic_targets, 2 * k + j, plain.critic_targets[j])
    assert not same(stacked.actor, 0, plains[1].actor)  # the seeds differ


def test_the_script_measures_on_the_cpu(tmp_path):
    out = tmp_path / "accelerator.md"
    assert main(["--out", str(out), "--device", "cpu", "--seeds", "1", "2", "--quick"]) == 0
    result = json.loads(out.with_suffix(".json").read_text())
    assert not result["errors"], result["errors"]
    rows = {(r["update"], r["seeds"]): r for r in result["rows"]}
    assert {("SB3 TD3 train(), batch 256", 1), ("SB3 PPO train(), minibatch 512", 1),
            ("TD3 in plain torch, eager", 1), ("TD3 in plain torch, eager", 2)} == set(rows)
    assert all(r["updates/s per seed"] > 0 for r in rows.values())
    assert "| TD3 in plain torch, eager | cpu | 2 |" in out.read_text()
