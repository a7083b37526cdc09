"""The per-phase table that `sim`, `sim --wire` and `fly` print."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["format_phases"]


def format_phases(phases: Sequence[Any], note: str = "") -> str:
    """One line per mission phase: errors 1 s before its end, cable peak, PWM range, xi."""
    head = (
        "phase             at      |p-p*| cm  |n,n*| deg  cable max deg  PWM range     xi1      xi2"
    )
    lines = [head + (f"   ({note})" if note else "")]
    for ph in phases:
        lines.append(
            f"{ph.start:6.1f}-{ph.end:6.1f} s {ph.sampled_at:7.2f}  {100 * ph.position_error:9.2f}"
            f"  {math.degrees(ph.attitude_error):10.2f}  {math.degrees(ph.max_cable_angle):13.2f}"
            f"  {ph.pwm_min:4d}-{ph.pwm_max:4d}  {ph.integral[0]:7.3f}  {ph.integral[1]:7.3f}"
        )
    return "\n".join(lines)
