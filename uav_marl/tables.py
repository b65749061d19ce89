"""Markdown tables: the one writer the project's reports and benchmarks share."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any


def format_cell(value: Any) -> str:
    """A table cell: floats with 3 significant digits (thousands separated from 1000 on)."""
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"
    return str(value)


def escape_cell(text: str) -> str:
    """A cell's text with the characters that would end the cell or the row escaped (a `|` in a
    label would split it into two columns, a newline would end the table)."""
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None,
                   formatter: Callable[[Any], str] = format_cell) -> str:
    """Rows of dicts as a GitHub markdown table.

    Args:
        rows: one mapping per row; a missing key gives an empty cell.
        columns: the columns in order (default: the keys of the first row).
        formatter: turns a value into its cell text (default `format_cell`).
    """
    columns = list(columns if columns is not None else (rows[0] if rows else ()))
    lines = ["| " + " | ".join(escape_cell(str(c)) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(escape_cell(formatter(row[c])) if c in row else "" for c in columns) + " |"
              for row in rows]
    return "\n".join(lines)
