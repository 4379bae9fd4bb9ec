"""Plain text output of the command line and the demo: fixed-width tables, JSON-able values."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import date, datetime
from pathlib import Path


def jsonable(value):
    if isinstance(value, datetime | date):
        return value.isoformat()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def format_table(names: Sequence[str], rows: Sequence[Sequence], max_width: int = 60) -> str:
    """A plain fixed-width text table (what a person reads in a terminal)."""

    def cell(v) -> str:
        s = "NULL" if v is None else str(jsonable(v))
        return s if len(s) <= max_width else s[: max_width - 1] + "…"

    cells = [[cell(v) for v in row] for row in rows]
    widths = [max([len(n), *(len(r[i]) for r in cells)]) for i, n in enumerate(names)]
    line = "+-" + "-+-".join("-" * w for w in widths) + "-+"
    out = [line, "| " + " | ".join(n.ljust(w) for n, w in zip(names, widths, strict=True)) + " |"]
    out.append(line)
    out += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
            for r in cells]
    out.append(line)
    out.append(f"({len(rows)} row{'s' if len(rows) != 1 else ''})")
    return "\n".join(out)
