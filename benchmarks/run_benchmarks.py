"""Run the benchmark suite and rewrite the generated blocks of BENCHMARKS.md.

Same as ``uav-marl bench``; ``--time-to-target`` runs the long training benchmark instead.
"""

from __future__ import annotations

import sys

from uav_marl.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", *sys.argv[1:]]))
