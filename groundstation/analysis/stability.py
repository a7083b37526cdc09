"""Gain certification for the PID law of Pereira & Dimarogonas (P&D Sections V-IX).

Two independent answers for the configured system and gains (docs/stability.md):

* **Analytic** (Assumption 2: m1 = m2 = M, l1 = l2 = l, d1 = -d2 = d): the closed loop's
  Jacobian is similar to a block-diagonal matrix of companion blocks C_n (13) -- (28)-(33)
  fully actuated, (39)-(40) with the attitude inner loop (36), (45) with the integral (43)
  -- and Routh's criterion (14)-(20) gives the conditions (41), (46) and Theorem 5. The
  garbled blocks are used as corrected in docs/errata.md ((31), (32), (39), (44), the integral's
  sign), and Theorem 5 is extended to a law that assumes any bar mass m^ (not only 0).
* **Numerical**: the full nonlinear closed loop (rigid plant (6)-(7), attitude loop
  (35)-(36), the law as implemented with its own bar mass) is linearised by Richardson-
  extrapolated central differences in minimal coordinates (24 of them, so no Section VI
  term is needed) at the TRUE bar mass's equilibrium with the steady integral of Theorem 5.
  Every eigenvalue is assigned to one motion of Remark 3 (z, theta, x, delta, y, psi).
  Outside Assumption 2 only this answer applies.

`certify` returns both as a `Certificate`. The parts are in groundstation/analysis/certificate/:
the inputs, the results, Routh's criterion (routh), the analytic blocks (analytic), the
closed loop in minimal coordinates (closed_loop) and the yaw damping's gain (yaw_damping).
"""

from __future__ import annotations

import math

from groundstation.analysis.certificate.analytic import analytic_conditions, assumption2_holds
from groundstation.analysis.certificate.closed_loop import ClosedLoop, numerical_modes
from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.results import Certificate, Condition, Mode

__all__ = ["HURWITZ_BOUND", "certify"]


HURWITZ_BOUND = -1e-9
"""1/s: the numerical condition of `certify`, every eigenvalue's real part below it."""


def certify(inp: CertInputs) -> Certificate:
    """Every condition for the configured system and gains, and the linearised spectrum.

    Under Assumption 2 the analytic conditions of `analytic_conditions` are listed together
    with the numerical spectrum's; outside it only the numerical spectrum certifies (the
    analytic blocks do not apply, a note says so). The numerical condition is that every
    eigenvalue has a negative real part (below -1e-9 1/s)."""
    notes: list[str] = []
    conditions: list[Condition] = []
    analytic = assumption2_holds(inp)
    if analytic:
        conditions += analytic_conditions(inp)
    else:
        notes.append(
            "Assumption 2 does not hold (m1 != m2, l1 != l2 or d1 != -d2): the analytic blocks "
            "(28)-(46) do not apply; certified from the numerical spectrum alone"
        )
    numerical, modes, slowest, xi_star = _numerical(inp)
    conditions += numerical
    if inp.law_bar_mass == 0.0 and inp.true_bar_mass > 0.0 and inp.ki_z > 0.0:
        notes.append(
            "the law assumes no bar (m^ = 0): start the integral near its steady value "
            f"{', '.join(f'{x:.3f}' for x in xi_star) or '?'} m s (errata: from 0 it may wind up)"
        )
    passed = all(c.passed for c in conditions)
    return Certificate(
        conditions=tuple(conditions),
        modes=tuple(modes),
        slowest=slowest,
        passed=passed,
        analytic=analytic,
        xi_star=xi_star,
        notes=tuple(notes),
    )


def _numerical(inp: CertInputs) -> tuple[list[Condition], list[Mode], Mode | None, tuple]:
    """The numerical answer: its conditions (an equilibrium at the set-point; every
    eigenvalue's real part below `HURWITZ_BOUND`), the modes, the slowest one and the steady
    integral xi* (m s; empty without the integral)."""
    conditions: list[Condition] = []
    modes: list[Mode] = []
    xi_star: tuple[float, ...] = ()
    try:
        loop = ClosedLoop(inp)
        modes, _A, q_star = numerical_modes(loop)
        if loop.integral:
            xi_star = tuple(float(x) for x in q_star[-2:])
    except ValueError as exc:
        conditions.append(
            Condition(
                "numerical: equilibrium at the set-point",
                math.nan,
                0.0,
                "upper",
                False,
                None,
                str(exc),
            )
        )
    slowest = max(modes, key=lambda md: md.eigenvalue.real) if modes else None
    if slowest is not None:
        re = slowest.eigenvalue.real
        conditions.append(
            Condition(
                "numerical: linearised closed loop Hurwitz, max Re(lambda) < 0",
                re,
                0.0,
                "upper",
                re < HURWITZ_BOUND,
                None,
                f"1/s; slowest mode: {slowest.motion}, time constant {slowest.time_constant:.3g} s",
            )
        )
    return conditions, modes, slowest, xi_star
