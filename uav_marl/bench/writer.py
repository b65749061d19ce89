"""The BENCHMARKS.md writer: generated blocks between markers, the hand-written notes kept."""

from __future__ import annotations

import os
from pathlib import Path

from uav_marl.config import atomic_write_text


def markers(block: str) -> tuple[str, str]:
    """The start and end markers of a generated block (e.g. 'suite', 'time-to-target')."""
    return f"<!-- bench:{block}:start -->", f"<!-- bench:{block}:end -->"


def write_benchmarks(path: str | os.PathLike, body: str, block: str = "suite") -> None:
    """Replace generated `block` of BENCHMARKS.md (between its markers) with `body`, keeping the rest;
    a file without the block gets it appended (a missing file starts as '# Benchmarks')."""
    path = Path(path)
    start, end = markers(block)
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    if start not in text:
        text = text.rstrip() + f"\n\n{start}\n{end}\n"
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1] if end in rest else "\n"
    atomic_write_text(path, f"{head}{start}\n{body.strip()}\n{end}{tail}")
