"""ARCHITECTURE.md's recipes, followed as written: the code is taken from its blocks.

The wind-component recipe edits two source files (a `WindConfig` switch and a sampler), so it is
applied to a copy of the package and checked in a fresh interpreter; the controller recipe is one
registration, run here and unregistered after."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uav_marl import controllers, make_config
from uav_marl.cli import UsageError, resolve_policies
from uav_marl.controllers import CONTROLLERS, make_controller
from uav_marl.core.wind import sample_wind
from uav_marl.core.world import memory_estimate
from uav_marl.evaluation import run_episodes

ROOT = Path(__file__).resolve().parents[1]


def recipe_blocks(heading: str) -> list[str]:
    """The python blocks of ARCHITECTURE.md's recipe `heading`, less the indent of their fence (the
    list item they sit in)."""
    text = (ROOT / "ARCHITECTURE.md").read_text()
    section = text.split(f"\n### {heading}", 1)[1].split("\n### ", 1)[0]
    return [re.sub(f"(?m)^{indent}", "", block)
            for indent, block in re.findall(r"(?ms)^( *)```python\n(.*?)^\1```", section)]


WIND_CHECKS = """
import json, sys
import numpy as np
import uav_marl
from uav_marl import World, make_config
from uav_marl.config import WIND_PRESETS
from uav_marl.core import move_to_action
from uav_marl.core.wind import WIND_COMPONENTS, sample_wind, wind_profile
from uav_marl.core.world import memory_estimate

assert uav_marl.__file__.startswith(sys.argv[1]), uav_marl.__file__  # the copy, not the checkout
assert list(WIND_COMPONENTS)[-1] == "updraft"


def static_episode(config, steps=5):
    world = World(config)
    world.reset(seed=0, uav_positions=np.zeros((3, 2)))
    hold = move_to_action(np.zeros((1, 3, 2)), config.uavs.r_max)  # no commanded move
    return [world.step(hold) for _ in range(steps)]


calm = dict(wind__direction_deg=90.0, wind__updraft_speed=1.5)
on = make_config(make_config(**calm, wind__updraft=True), wind="none")  # a preset not naming it: off
assert not on.wind.updraft and not make_config(make_config(wind__updraft=True), wind="paper").wind.updraft
for step in static_episode(on):
    assert np.all(step.wind == 0.0) and np.all(step.drift == 0.0)

WIND_PRESETS["updraft_only"] = frozenset({"updraft"})  # a preset naming it: on
named = make_config(make_config(**calm), wind="updraft_only")
assert named.wind.updraft and not named.wind.constant
for k, step in enumerate(static_episode(named), start=1):
    np.testing.assert_allclose(step.wind, [[0.0, 1.5]], atol=1e-12)  # blowing north
    np.testing.assert_allclose(step.uav_position[0], [[0.0, 1.5 * k]] * 3, atol=1e-9)
    np.testing.assert_allclose(step.drift, 1.5, atol=1e-12)
assert make_config(wind="none", wind__updraft=True).wind.updraft  # a field override names it too

paper = make_config().wind
turbulence = sample_wind(paper, 50, 2, np.random.default_rng(1)).turbulence
print(json.dumps({"turbulence": turbulence.tolist(),
                  "memory": memory_estimate(make_config(), 4),
                  "profile": wind_profile(steps=8).updraft[:, 0].tolist()}))
"""


def test_the_wind_component_recipe_is_off_unless_named_and_counted(tmp_path):
    fields, sampler = recipe_blocks("A wind component")
    package = tmp_path / "uav_marl"
    shutil.copytree(ROOT / "uav_marl", package, ignore=shutil.ignore_patterns("__pycache__"))
    sections = package / "config" / "sections.py"
    text = sections.read_text()
    start = text.index("class WindConfig(")
    end = text.index("\n\n\n", start)  # the end of the class body
    sections.write_text(text[:end] + "\n" + fields.rstrip("\n") + text[end:])
    wind = package / "core" / "wind.py"
    wind.write_text(wind.read_text() + "\n\n" + sampler)

    done = subprocess.run([sys.executable, "-c", WIND_CHECKS, str(tmp_path)], cwd=tmp_path, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(tmp_path)}, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    # the built-in components draw as before, and the memory estimate counts one more wind array
    paper = make_config()
    built_in = sample_wind(paper.wind, 50, 2, np.random.default_rng(1))
    np.testing.assert_array_equal(out["turbulence"], built_in.turbulence)
    assert out["memory"] == memory_estimate(paper, 4) + paper.episode.max_steps * 4 * 2 * 8
    np.testing.assert_allclose(out["profile"], [[1.0, 0.0]] * 8)  # wind_profile draws it, switched on


@pytest.fixture
def lead_the_hotspot():
    [block] = recipe_blocks("A controller")
    exec(block, dict(vars(controllers)))  # as if written in controllers.py: it registers itself
    try:
        yield CONTROLLERS["lead_the_hotspot"]
    finally:
        CONTROLLERS.unregister("lead_the_hotspot")


def test_the_controller_recipe_flies_to_the_hotspots_and_is_an_evaluate_target(lead_the_hotspot):
    config = make_config()
    _, [lead] = run_episodes(make_controller("lead_the_hotspot", config), config, "eval-a", record=True)
    _, [static] = run_episodes(make_controller("static", config), config, "eval-a", record=True)
    off_station = np.linalg.norm(lead.uav_position[-50:] - lead.hotspot_centre[-50:], axis=-1)
    assert off_station.max() < config.uavs.r_max  # on station at the end, against the wind
    assert lead.r_fair.mean() > static.r_fair.mean()
    policies, _, _ = resolve_policies(["lead=lead_the_hotspot"], None)  # what `uav-marl evaluate` builds
    assert isinstance(policies["lead"], lead_the_hotspot)


def test_a_recipe_controller_is_no_target_once_unregistered():
    assert "lead_the_hotspot" not in CONTROLLERS
    with pytest.raises(UsageError, match="not a run directory or controller: lead_the_hotspot"):
        resolve_policies(["lead_the_hotspot"], None)
