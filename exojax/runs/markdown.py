"""report.md's tables, written once for every report (a comparison's, the methods study's, a
cohort's): Markdown pipe tables, and the cells that hold a mean ± sd or a missing value.

Each function returns lines (or one line) that a report joins with newlines.
"""

from __future__ import annotations

# A cell with no value (an en dash).
MISSING = "–"


def row(cells) -> str:
    """One table row: `| a | b | c |`, each cell as `str` gives it."""
    return "| " + " | ".join(str(cell) for cell in cells) + " |"


def rule(columns: int) -> str:
    """The line under a table's header: `|---|---|...|`, one `---|` per column."""
    return "|" + "---|" * columns


def table(header, rows) -> list[str]:
    """A table's lines: the header, its rule and a line per row."""
    return [row(header), rule(len(header)), *(row(r) for r in rows)]


def pm(stat: dict, fmt: str) -> str:
    """`mean ± sd` of {"mean", "sd"}, each formatted by `fmt` ("{:.4g}", say)."""
    return f"{fmt.format(stat['mean'])} ± {fmt.format(stat['sd'])}"


def number(value, fmt: str, missing: str = MISSING) -> str:
    """`value` formatted by `fmt`, or `missing` for None."""
    return missing if value is None else fmt.format(value)
