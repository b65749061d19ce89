"""Layers and shared helpers: the library never imports the application, the bench package uses
public hooks and RunDir only, and the one atomic writer and markdown-table writer."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest

from uav_marl.bench import core_step_cost, simulator
from uav_marl.config import atomic_path, atomic_write_text
from uav_marl.core import World
from uav_marl.tables import markdown_table

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = [*sorted((ROOT / "uav_marl" / "config").glob("*.py")), *sorted((ROOT / "uav_marl" / "core").glob("*.py")),
           *sorted((ROOT / "wrappers").glob("*.py")),
           *(ROOT / "uav_marl" / name for name in ("__init__.py", "env.py", "controllers.py", "evaluation.py",
                                                   "evaluation_targets.py", "policy.py", "render.py", "tables.py",
                                                   "torchrl.py", "benchmarl.py"))]
"""The library layer (ARCHITECTURE.md): config, core, the faces (the optional TorchRL env and BenchMARL task
too), controllers, evaluation, policy."""
APPLICATION = ("uav_marl.train", "uav_marl.cli", "uav_marl.report", "uav_marl.bench", "uav_marl.demo",
               "uav_marl.animate", "uav_marl.analysis", "uav_marl.study", "uav_marl.provenance")
TOP_LEVEL_IMPORTS_ONLY = [*sorted((ROOT / "uav_marl" / "bench").glob("*.py")),
                          *sorted((ROOT / "uav_marl" / "study").glob("*.py")), ROOT / "uav_marl" / "demo.py",
                          *sorted((ROOT / "train").glob("*.py")), ROOT / "uav_marl" / "report.py",
                          ROOT / "uav_marl" / "animate.py", ROOT / "uav_marl" / "provenance.py",
                          ROOT / "uav_marl" / "analysis.py", *sorted((ROOT / "train" / "algorithms").glob("*.py"))]
"""Application modules that import at the top of the file only (the rest follow, see the report)."""


def imported_modules(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_library_never_imports_the_application(path):
    imports = imported_modules(ast.parse(path.read_text()))
    assert not [m for m in imports if m.startswith(APPLICATION)]


@pytest.mark.parametrize("path", TOP_LEVEL_IMPORTS_ONLY, ids=lambda p: str(p.relative_to(ROOT)))
def test_application_modules_import_at_the_top(path):
    tree = ast.parse(path.read_text())
    nested = [node.lineno for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
              for inner in ast.walk(node) if isinstance(inner, (ast.Import, ast.ImportFrom))]
    assert not nested, f"imports inside functions at lines {nested}"


def test_bench_uses_public_hooks_and_the_run_directory_object():
    for path in sorted((ROOT / "uav_marl" / "bench").glob("*.py")):
        tree = ast.parse(path.read_text())
        private = [node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)
                   and node.attr.startswith("_") and not node.attr.startswith("__")
                   and not (isinstance(node.value, ast.Name) and node.value.id == "torch")]
        assert not private, (path.name, private)
        strings = [node.value for node in ast.walk(tree)
                   if isinstance(node, ast.Constant) and isinstance(node.value, str)]
        for name in ("manifest.json", "config.yaml", "train.csv", "eval.csv", "final_model.zip"):
            assert not [s for s in strings if name in s], (path.name, name)


def test_core_step_cost_times_every_stage_through_the_hook(monkeypatch):
    """The row holds the step's time, then one time per stage of `World.stage_calls` in its order,
    each measured on that stage's own callable; agent-steps/s follows from the step's time. (The
    clock is a fake: the plumbing is checked, not the machine's speed.)"""
    timed = []

    def fake_seconds_per_call(fn, repeats=5, min_seconds=0.2):
        fn()  # every callable runs once: a stage that fails fails here
        timed.append(fn)
        return len(timed) * 1e-6  # the step 1 us, the stages 2, 3, ... us

    handed_out = {}
    stage_calls = World.stage_calls

    def recorded_stage_calls(self, actions):
        handed_out.update(stage_calls(self, actions))
        return dict(handed_out)

    monkeypatch.setattr(simulator, "seconds_per_call", fake_seconds_per_call)
    monkeypatch.setattr(World, "stage_calls", recorded_stage_calls)
    row = core_step_cost(2, repeats=1)
    stages = list(handed_out)
    assert stages == ["mobility", "channel", "fading", "metrics", "aoa", "observation"]
    assert list(row) == ["B", "fading sampler", "step (us)", "agent-steps/s", *(f"{s} (us)" for s in stages)]
    assert timed[1:] == list(handed_out.values())
    assert [row["step (us)"], *(row[f"{s} (us)"] for s in stages)] == pytest.approx(range(1, 2 + len(stages)))
    assert row["B"] == 2 and row["agent-steps/s"] == pytest.approx(2 * 3 / 1e-6)


def test_atomic_writes_keep_the_old_file_on_failure_and_honour_the_umask(tmp_path):
    target = tmp_path / "sub" / "table.md"
    atomic_write_text(target, "old\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.suffix == ".md" and tmp.parent == target.parent
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert target.read_text() == "old\n" and sorted(p.name for p in target.parent.iterdir()) == ["table.md"]
    previous = os.umask(0o022)
    try:
        atomic_write_text(target, "new\n")
    finally:
        os.umask(previous)
    assert target.read_text() == "new\n" and (target.stat().st_mode & 0o777) == 0o644


def test_markdown_table():
    rows = [{"name": "a", "value": 1234.5, "share": 0.123456}, {"name": "b", "share": 2}]
    assert markdown_table(rows) == ("| name | value | share |\n|---|---|---|\n| a | 1,234 | 0.123 |\n| b |  | 2 |")
    assert markdown_table(rows, ["share"], formatter=repr) == "| share |\n|---|\n| 0.123456 |\n| 2 |"
