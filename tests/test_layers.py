"""Layers and shared helpers: the library never imports the application, the bench package uses
public hooks and RunDir only, and the one atomic writer and markdown-table writer."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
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
                                                   "evaluation_dir.py", "evaluation_targets.py", "policy.py",
                                                   "render.py", "tables.py", "torchrl.py", "benchmarl.py",
                                                   "messages.py"))]
"""The library layer (ARCHITECTURE.md): config, core, the faces (the optional TorchRL env and BenchMARL task
too), controllers, evaluation, policy."""
APPLICATION = ("uav_marl.train", "uav_marl.cli", "uav_marl.report", "uav_marl.bench", "uav_marl.demo",
               "uav_marl.animate", "uav_marl.analysis", "uav_marl.study", "uav_marl.provenance")
SOURCES = {"uav_marl": ROOT / "uav_marl", "uav_marl.train": ROOT / "train", "uav_marl.wrappers": ROOT / "wrappers"}
"""Where each installed package's modules live (pyproject's package-dir)."""


def test_every_module_has_a_layer():
    modules = [path for folder in SOURCES.values() for path in sorted(folder.rglob("*.py"))]
    library = {path.resolve() for path in LIBRARY}
    unplaced = [module_name(path) for path in modules
                if path.resolve() not in library and not in_application(module_name(path))]
    assert not unplaced, f"modules in neither LIBRARY nor APPLICATION (ARCHITECTURE.md's layers): {unplaced}"


def module_name(path: Path) -> str:
    """The import name of a source file, e.g. train/rundir.py -> uav_marl.train.rundir."""
    for package, folder in sorted(SOURCES.items(), key=lambda item: -len(item[0])):
        if path.is_relative_to(folder):
            return ".".join([package, *path.relative_to(folder).with_suffix("").parts]).removesuffix(".__init__")
    raise ValueError(path)


def in_application(name: str) -> bool:
    """Whether module `name` belongs to the application layer (uav_marl.benchmarl is not uav_marl.bench)."""
    return any(name == package or name.startswith(package + ".") for package in APPLICATION)


MODULES = sorted(path for folder in SOURCES.values() for path in folder.rglob("*.py"))
"""Every source module of the package (uav_marl/, train/, wrappers/)."""
LAZY_IMPORTS_ALLOWED = {
    ROOT / "uav_marl" / "cli.py": "each command imports torch, SB3, Ray or matplotlib only when it runs, so that "
                                  "`uav-marl --help` and config errors are fast and work without the extras",
    ROOT / "uav_marl" / "bench" / "accelerator.py": "it runs as a plain script on a GPU machine that has torch "
                                                   "alone: SB3, gymnasium and the project load only where needed",
}
"""Application modules allowed to import inside functions, on purpose, each with its reason
(`test_uav_marl_help_imports_no_torch` checks the CLI's)."""
TOP_LEVEL_IMPORTS_ONLY = [path for path in MODULES if in_application(module_name(path))
                          and path not in LAZY_IMPORTS_ALLOWED]
"""Application modules, which import at the top of the file only (an optional dependency is a
guarded top-level import), bar the allowed ones."""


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


def test_uav_marl_help_imports_no_torch():
    """The reason cli.py may import inside functions (`LAZY_IMPORTS_ALLOWED`): `uav-marl --help`
    loads neither torch, SB3 nor Ray (a fresh interpreter; this one has them loaded already)."""
    code = ("import sys\nfrom uav_marl.cli import main\nrc = main(['--help'])\n"
            "print(rc, sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'stable_baselines3', 'ray'}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert done.stdout.startswith("usage: uav-marl COMMAND") and "  train  " in done.stdout
    assert done.stdout.splitlines()[-1] == "0 []"


def test_uav_marl_train_help_imports_no_torch():
    """`uav-marl train --help` builds its flags from the config dataclasses and the algorithm registry,
    which load no torch: the runner is imported only once the flags have parsed."""
    code = ("import sys\nfrom uav_marl.cli import main\ntry:\n    main(['train', '--help'])\n"
            "except SystemExit as stop:\n    rc = stop.code\n"
            "print(rc, sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'stable_baselines3', 'ray'}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert "--td3.learning-rate" in done.stdout and "--ppo.n-steps" in done.stdout
    assert done.stdout.splitlines()[-1] == "0 []"


LINE_LIMIT = 400
"""A module over this many lines must be one concern, named in ARCHITECTURE.md's table."""


def long_module_table(text: str) -> dict[str, str]:
    """{module path: its one concern} from ARCHITECTURE.md's table of modules over 400 lines."""
    section = text.split("### Modules over 400 lines", 1)[1].split("\n#", 1)[0]
    rows = [line.split("|")[1:3] for line in section.splitlines() if line.startswith("| `")]
    return {path.strip().strip("`"): concern.strip() for path, concern in rows}


def test_every_module_over_400_lines_is_one_concern_named_in_the_architecture():
    long = {str(path.relative_to(ROOT)): len(path.read_text().splitlines()) for path in MODULES}
    long = {path: lines for path, lines in long.items() if lines > LINE_LIMIT}
    table = long_module_table((ROOT / "ARCHITECTURE.md").read_text())
    assert all(table.values()), "every row says the module's one concern"
    missing = sorted(set(long) - set(table))
    assert not missing, f"over {LINE_LIMIT} lines but not in ARCHITECTURE.md's table (split them, or name the " \
                        f"one concern): {', '.join(f'{p} ({long[p]})' for p in missing)}"
    assert not sorted(set(table) - set(long)), "rows for modules no longer over the limit (remove them)"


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
