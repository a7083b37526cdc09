"""The per-phase summary computed from every tick's row at once: the definition the running
statistics (`groundstation.summary.PhaseStats`) are checked against."""

from __future__ import annotations

import numpy as np

from groundstation.config import Mission
from groundstation.summary import PhaseSummary, phase_bounds


def summarise(h: dict[str, np.ndarray], mission: Mission, duration: float) -> list[PhaseSummary]:
    """Errors 1 s before each phase ends (the first row at or after max(start, end - 1 s),
    else the last row), peaks over each phase's rows; `h`: per-row arrays t, p, n, sp_p,
    sp_n, cable_angle, pwm_min, pwm_max, xi."""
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
