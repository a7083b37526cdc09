"""The per-phase table that `sim`, `sim --wire` and `fly` print."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["format_phases"]


#: The table's columns: title, width, cell of a phase. Every header and row has the same width
#: (under 80 columns), one space apart, numbers right-aligned under their titles.
_COLUMNS: tuple[tuple[str, int, Callable[[Any], str]], ...] = (
    ("phase", 13, lambda ph: f"{ph.start:5.1f}-{ph.end:5.1f} s"),
    ("at s", 7, lambda ph: f"{ph.sampled_at:.2f}"),
    ("|p-p*| cm", 9, lambda ph: f"{100 * ph.position_error:.2f}"),
    ("|n,n*| deg", 10, lambda ph: f"{math.degrees(ph.attitude_error):.2f}"),
    ("cable deg", 9, lambda ph: f"{math.degrees(ph.max_cable_angle):.2f}"),
    ("PWM range", 9, lambda ph: f"{ph.pwm_min:4d}-{ph.pwm_max:4d}"),
    ("xi1", 7, lambda ph: f"{ph.integral[0]:.3f}"),
    ("xi2", 7, lambda ph: f"{ph.integral[1]:.3f}"),
)


def format_phases(phases: Sequence[Any], note: str = "") -> str:
    """One line per mission phase: errors 1 s before its end (at s), cable peak from vertical,
    PWM range, the integral states xi_i (P&D (43)); `note` on a line of its own above."""
    head = " ".join(
        title.ljust(width) if k == 0 else title.rjust(width)
        for k, (title, width, _) in enumerate(_COLUMNS)
    )
    lines = [f"({note})"] if note else []
    lines.append(head)
    for ph in phases:
        lines.append(" ".join(cell(ph).rjust(width) for _, width, cell in _COLUMNS))
    return "\n".join(lines)
