"""The per-phase summary that `sim`, `sim --wire` and `fly` print: errors sampled 1 s before
each mission phase ends, peaks over the phase."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from groundstation.config import Mission

__all__ = ["PhaseSummary", "format_phases", "phase_bounds", "summarise"]


@dataclass(frozen=True)
class PhaseSummary:
    """One mission phase, measured on the plant's truth."""

    start: float
    end: float
    sampled_at: float
    position_error: float  # m, |p - p*| of the bar at sampled_at
    attitude_error: float  # rad, angle between n and n* at sampled_at
    max_cable_angle: float  # rad from vertical, over the phase
    pwm_min: int
    pwm_max: int
    integral: tuple[float, float]


def phase_bounds(mission: Mission, duration: float) -> list[tuple[float, float]]:
    """Phases between consecutive mission events (target changes, disturbances)."""
    events = {t.t for t in mission.targets} | {d.t for d in mission.disturbances} | {0.0}
    cuts = [*sorted(e for e in events if e < duration), duration]
    return [(a, b) for a, b in pairwise(cuts) if b > a]


def summarise(h: dict[str, np.ndarray], mission: Mission, duration: float) -> list[PhaseSummary]:
    """Errors 1 s before each phase ends (the paper's 59, 69, 89 s ...), peaks over phases."""
    t = h["t"]
    out = []
    for a, b in phase_bounds(mission, duration):
        sel = (t >= a) & (t < b)
        if not sel.any():
            continue
        at = max(a, b - 1.0)
        k = int(np.searchsorted(t, at))
        k = min(k, len(t) - 1)
        pe = float(np.linalg.norm(h["p"][k] - h["sp_p"][k]))
        ae = float(np.arccos(np.clip(np.dot(h["n"][k], h["sp_n"][k]), -1.0, 1.0)))
        out.append(
            PhaseSummary(
                start=a,
                end=b,
                sampled_at=float(t[k]),
                position_error=pe,
                attitude_error=ae,
                max_cable_angle=float(np.max(h["cable_angle"][sel])),
                pwm_min=int(np.min(h["pwm_min"][sel])),
                pwm_max=int(np.max(h["pwm_max"][sel])),
                integral=(float(h["xi"][k][0]), float(h["xi"][k][1])),
            )
        )
    return out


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


def format_phases(phases: Sequence[PhaseSummary], note: str = "") -> str:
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
