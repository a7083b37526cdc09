"""The per-phase summary that `sim`, `sim --wire` and `fly` print: errors sampled 1 s before
each mission phase ends, peaks over the phase."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from groundstation.config import Mission

__all__ = ["PhaseSummary", "format_phases", "phase_bounds", "phase_line", "summarise"]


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


def phase_line(ph: PhaseSummary) -> str:
    """One phase's row of the table."""
    return (
        f"{ph.start:6.1f}-{ph.end:6.1f} s {ph.sampled_at:7.2f}  {100 * ph.position_error:9.2f}"
        f"  {math.degrees(ph.attitude_error):10.2f}  {math.degrees(ph.max_cable_angle):13.2f}"
        f"  {ph.pwm_min:4d}-{ph.pwm_max:4d}  {ph.integral[0]:7.3f}  {ph.integral[1]:7.3f}"
    )


def format_phases(phases: Sequence[PhaseSummary], note: str = "") -> str:
    """One line per mission phase: errors 1 s before its end, cable peak, PWM range, xi."""
    head = (
        "phase             at      |p-p*| cm  |n,n*| deg  cable max deg  PWM range     xi1      xi2"
    )
    lines = [head + (f"   ({note})" if note else "")]
    lines += [phase_line(ph) for ph in phases]
    return "\n".join(lines)
