"""Where a result came from: the CPU it ran on, the code revision and the package versions.

Run manifests (`train.runner`), benchmark blocks (`bench.timing.machine_description`) and study
reports all record provenance through these three functions, so they say it the same way.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

import gymnasium
import numpy
import pettingzoo
import stable_baselines3
import supersuit
import torch

import uav_marl


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on."""
    return {"python": platform.python_version(), "uav_marl": uav_marl.__version__, "numpy": numpy.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__, "pettingzoo": pettingzoo.__version__,
            "stable_baselines3": stable_baselines3.__version__, "supersuit": getattr(supersuit, "__version__", "?")}


def code_revision() -> str | None:
    """The git commit of the checkout this process imports uav_marl from, with "+dirty" when its
    tracked files differ from that commit; None where that cannot be told (an installed copy, no git)."""
    root = Path(uav_marl.__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:
        def git(*args: str) -> str:
            # --no-optional-locks: no index refresh, so runs starting side by side never contend for it
            return subprocess.run(["git", "--no-optional-locks", "-C", str(root), *args], capture_output=True,
                                  text=True, check=True, timeout=30).stdout.strip()

        commit, changes = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if changes else "")
