"""What the P&D gain certificate says: each checked `Condition`, each `Mode` of the
linearised closed loop by motion of Remark 3, and the whole `Certificate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["MOTIONS", "Certificate", "Condition", "Mode"]

MOTIONS = ("z", "theta", "x", "delta", "y", "psi")
"""The motions of Remark 3, in the order of (27)."""


@dataclass(frozen=True)
class Condition:
    """One checked condition. kind "lower": passes iff value > bound, margin = value/bound;
    "upper": passes iff value < bound, margin = bound/value. margin is None where a ratio
    means nothing (a bound of 0). A margin above 1 passes."""

    name: str
    value: float
    bound: float
    kind: str
    passed: bool
    margin: float | None
    detail: str = ""

    @staticmethod
    def make(name: str, value: float, bound: float, kind: str, detail: str = "") -> Condition:
        if kind == "lower":
            passed = value > bound
            margin = value / bound if bound > 0.0 else None
        elif kind == "upper":
            passed = value < bound
            margin = bound / value if (bound > 0.0 and value > 0.0) else None
            if bound > 0.0 and value <= 0.0:
                margin = math.inf
        else:
            raise ValueError(f"kind must be 'lower' or 'upper', got {kind!r}")
        return Condition(name, float(value), float(bound), kind, bool(passed), margin, detail)


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of the linearised closed loop. motion: one of MOTIONS.
    time_constant: 1/(-Re lambda), s (inf on the imaginary axis, negative if unstable).
    damping: -Re lambda / |lambda| (1 for a real stable eigenvalue).  frequency: |lambda|."""

    motion: str
    eigenvalue: complex
    time_constant: float
    damping: float
    frequency: float

    @staticmethod
    def of(motion: str, lam: complex) -> Mode:
        lam = complex(lam)
        re, mag = lam.real, abs(lam)
        tau = math.inf if re == 0.0 else -1.0 / re
        zeta = -re / mag if mag > 0.0 else 1.0
        return Mode(motion, lam, tau, zeta, mag)


@dataclass(frozen=True)
class Certificate:
    """conditions: every checked condition.  modes: every eigenvalue of the linearised
    closed loop, grouped by motion.  slowest: the mode with the largest real part.
    passed: every condition passed.  analytic: Assumption 2 holds (the analytic blocks
    apply).  xi_star: the steady integral used (m s).  notes: remarks for the operator."""

    conditions: tuple[Condition, ...]
    modes: tuple[Mode, ...]
    slowest: Mode | None
    passed: bool
    analytic: bool
    xi_star: tuple[float, ...]
    notes: tuple[str, ...] = field(default=())

    @property
    def failed(self) -> tuple[Condition, ...]:
        return tuple(c for c in self.conditions if not c.passed)
