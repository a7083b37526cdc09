"""`groundstation bench`'s tables: the measurements (name, value, unit, what it means), the
machine line above them, and the project's aims beside the measured numbers."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Aim", "Row", "format_aims", "format_rows", "machine_line"]

Row = tuple[str, str, str, str]
"""One measurement: its name, value, unit and what it means (with its aim, if any)."""


def format_rows(rows: Sequence[Row]) -> str:
    """The measurements as a table under a header, the last column unpadded."""
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    head = ("measurement", "value", "unit", "what this means")
    widths = [max(w, len(h)) for w, h in zip(widths, head, strict=False)]
    lines = []
    for r in (head, *rows):
        lines.append(
            "  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True)) + "  " + r[3]
        )
    lines.insert(1, "-" * (sum(widths) + 6 + len(head[3])))
    return "\n".join(lines)


def machine_line() -> str:
    """When and where the numbers were taken: date, CPUs, load average."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return (
        f"{time.strftime('%Y-%m-%d %H:%M:%S')}, {os.cpu_count()} CPUs, load average "
        f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (numbers are wall time on this machine; "
        "a busy machine inflates them)"
    )


@dataclass(frozen=True)
class Aim:
    """One of the project's speed and size aims (docs/benchmarks.md): `value` (in `unit`)
    against `target`; op "<" or ">="."""

    name: str
    value: float
    unit: str
    op: str
    target: float

    @property
    def met(self) -> bool:
        return self.value < self.target if self.op == "<" else self.value >= self.target


def format_aims(aims: Sequence[Aim]) -> str:
    """The closing table of `groundstation bench`: each aim, its measured number, met or not."""

    def num(x: float) -> str:
        return f"{x:.0f}" if abs(x) >= 10 else f"{x:.1f}"

    rows = [(a.name, f"{num(a.value)} {a.unit}", f"{a.op} {num(a.target)} {a.unit}") for a in aims]
    head = ("aim", "measured", "target")
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths, strict=True)) + "  met"]
    lines.append("-" * (sum(widths) + 9))
    for cells, aim in zip(rows, aims, strict=True):
        line = "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))
        lines.append(line + ("  yes" if aim.met else "  NO"))
    return "\n".join(lines)
