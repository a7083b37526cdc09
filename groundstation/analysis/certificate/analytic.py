"""The analytic answer of the gain certificate under Assumption 2 (m1 = m2, l1 = l2,
d1 = -d2): the closed loop's companion blocks (28)-(33) fully actuated, (39)-(40) with the
attitude inner loop (36), (45) with the integral (43), as corrected in docs/errata.md, with
Theorem 5 extended to a law that assumes any bar mass m^; and the conditions (41), (46) and
Theorem 5 from Routh's criterion (14)-(20).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.results import Condition
from groundstation.analysis.certificate.routh import companion, gamma3, gamma4, gamma5, is_hurwitz
from groundstation.control.pid_law import (
    sat_inv,
    sat_slope,
)

__all__ = [
    "analytic_blocks",
    "analytic_conditions",
    "analytic_eigenvalues",
    "assumption2_holds",
    "steady_integral_prediction",
    "yaw_damping_interval",
]


def assumption2_holds(inp: CertInputs, rtol: float = 1e-9) -> bool:
    """Assumption 2: m1 = m2, l1 = l2, d1 = -d2."""
    (m1, m2), (l1, l2), (d1, d2) = inp.vehicle_masses, inp.cable_lengths, inp.attachments

    def same(a: float, b: float) -> bool:
        return abs(a - b) <= rtol * max(abs(a), abs(b), 1e-12)

    return same(m1, m2) and same(l1, l2) and same(d1, -d2) and d1 != 0.0


def _vertical_factors(inp: CertInputs) -> tuple[float, float]:
    """(c_z, c_theta): the factors the vertical blocks carry for a law with bar mass m^,
    c_z = (2M + m^)/(2M + m), c_theta = d^2 (2M + m^)/(J + 2 d^2 M) ((28)-(29), (45),
    Theorem 5 with m^ = 0; m^ = m gives the paper's 1 and d^2 (2M + m)/(J + 2 d^2 M))."""
    M, m, mh = inp.vehicle_masses[0], inp.true_bar_mass, inp.law_bar_mass
    d, J = inp.attachments[0], inp.bar_inertia
    return (2 * M + mh) / (2 * M + m), d * d * (2 * M + mh) / (J + 2 * d * d * M)


def _required_accel(inp: CertInputs) -> float:
    """g (m - m^)/(2M + m^): what the integral (or, without it, the PD) must add per unit of
    the law's vertical mass M + m^/2 to hold the true bar."""
    M, m, mh = inp.vehicle_masses[0], inp.true_bar_mass, inp.law_bar_mass
    return inp.gravity * (m - mh) / (2 * M + mh)


def steady_integral_prediction(inp: CertInputs) -> tuple[float, float]:
    """(gamma, sigma'(gamma)) of Theorem 5 generalised: gamma = sigma^{-1}(g (m - m^)/(2M + m^),
    sigma_iz), so xi* = gamma / k_iz (positive sign per errata). ValueError if sigma_iz
    cannot supply it."""
    a = _required_accel(inp)
    gamma = float(sat_inv(a, inp.sat_iz))
    return gamma, float(sat_slope(gamma, inp.sat_iz))


def analytic_blocks(
    inp: CertInputs, attitude_loop: bool = True, integral: bool = True
) -> dict[str, tuple[float, ...]]:
    """The companion coefficients (a0, ..., a_{n-1}) of each block, Assumption 2.

    Fully actuated (no attitude loop): (28)-(33) with (31), (32) corrected; with the attitude
    loop: (39)-(40) with p = (g/l, (g/l)(m/2M), k_theta) for x, delta and y (errata); with
    the integral: (45), generalised to the law's bar mass m^ (Theorem 5 is m^ = 0):
        A_z = C3(c_z (k_iz sigma'(gamma), k_pz, k_dz)), A_theta = C3(c_theta (...)).
    Without the integral and m^ != m the equilibrium sits where the PD carries the missing
    weight, k_pz sigma(e, sigma_pz) = -g (m - m^)/(2M + m^), and k_pz enters as k_pz sigma'(e).
    The horizontal blocks hold the true bar mass m (the tension at the equilibrium).
    """
    if not assumption2_holds(inp):
        raise ValueError("the analytic blocks need Assumption 2 (m1 = m2, l1 = l2, d1 = -d2)")
    g, M, m = inp.gravity, inp.vehicle_masses[0], inp.true_bar_mass
    ell, d, J, kt = inp.cable_lengths[0], inp.attachments[0], inp.bar_inertia, inp.attitude_gain
    (kpx, kpy, kpz), (kdx, kdy, kdz) = inp.kp, inp.kd
    cz, cth = _vertical_factors(inp)
    if integral:
        _gamma, slope = steady_integral_prediction(inp)
        kiz = inp.ki_z * slope
        z, th = tuple(cz * c for c in (kiz, kpz, kdz)), tuple(cth * c for c in (kiz, kpz, kdz))
    else:
        a = _required_accel(inp)
        e = float(sat_inv(-a / kpz, inp.sat_p[2])) if a != 0.0 else 0.0
        kpz_eff = kpz * float(sat_slope(e, inp.sat_p[2]))
        z, th = (cz * kpz_eff, cz * kdz), (cth * kpz_eff, cth * kdz)
    p2 = (g / ell) * m / (2 * M)
    p_lin, p_psi = (g / ell, p2, kt), ((g / ell) * d * d * m / J, p2, kt)
    if attitude_loop:
        hx = gamma5(p_lin, (kpx, kdx))
        hd = gamma3(p_lin, (kpx, kdx))
        hy = gamma5(p_lin, (kpy, kdy))
        hpsi = gamma5(p_psi, (kpy, kdy))
    else:
        hx = gamma4(p_lin, (kpx, kdx))
        hd = (kpx + p2, kdx)
        hy = gamma4(p_lin, (kpy, kdy))
        hpsi = gamma4(p_psi, (kpy, kdy))
    if inp.k_psi != 0.0:  # beyond P&D: the yaw damping moves only A_psi's s coefficient
        a0, a1, *rest = hpsi
        hpsi = (a0, a1 - p_psi[0] * inp.k_psi * (kt if attitude_loop else 1.0), *rest)
    return {"z": z, "theta": th, "x": hx, "delta": hd, "y": hy, "psi": hpsi}


def yaw_damping_interval(inp: CertInputs) -> tuple[float, float]:
    """(lo, hi): A_psi of (39)-(40) with the yaw damping k_psi of `PidLaw.yaw_damping` is
    Hurwitz iff lo < k_psi < hi (Assumption 2; needs (41) for the y gains).

    The term adds k_psi psi' to the vehicles' (differential) y input, so A_psi =
    Gamma5(p, (k_py, k_dy)) with a1 = p3 p1 (k_dy - k_psi) instead of p3 p1 k_dy, p =
    ((g/l) d^2 m/J, p_h, k_theta). k_psi enters the Routh table (19) of the quintic only
    through its last two pivots; they are positive iff
    a4 (a1 - a0/a4)^2 - a2 gamma (a1 - a0/a4) + gamma^2 a0 < 0, gamma = k_dy p3 - k_py of
    (20), i.e. iff a1 - p1 k_py lies between gamma r- and gamma r+, the roots of
    r^2 - (k_py + p1 + p2) r + p1 k_py = 0. Hence
    k_psi in (k_dy - (p1 k_py + gamma r+)/(p3 p1), k_dy - (p1 k_py + gamma r-)/(p3 p1)):
    (-0.084, 1.663) 1/s for the paper's system and gains (docs/stability.md)."""
    if not assumption2_holds(inp):
        raise ValueError("the yaw-damping bound needs Assumption 2 (m1 = m2, l1 = l2, d1 = -d2)")
    g, M, m, ell = inp.gravity, inp.vehicle_masses[0], inp.true_bar_mass, inp.cable_lengths[0]
    d, J, p3 = inp.attachments[0], inp.bar_inertia, inp.attitude_gain
    kp, kd = inp.kp[1], inp.kd[1]
    p1, p2 = (g / ell) * d * d * m / J, (g / ell) * m / (2 * M)
    gamma = kd * p3 - kp
    s = kp + p1 + p2
    root = math.sqrt(max(s * s - 4.0 * p1 * kp, 0.0))
    r_lo, r_hi = (s - root) / 2.0, (s + root) / 2.0
    return kd - (p1 * kp + gamma * r_hi) / (p3 * p1), kd - (p1 * kp + gamma * r_lo) / (p3 * p1)


def analytic_eigenvalues(
    inp: CertInputs, attitude_loop: bool = True, integral: bool = True
) -> dict[str, np.ndarray]:
    """Eigenvalues of each analytic block (roots of its characteristic polynomial)."""
    return {
        k: np.linalg.eigvals(companion(a))
        for k, a in analytic_blocks(inp, attitude_loop, integral).items()
    }


def analytic_conditions(inp: CertInputs) -> list[Condition]:
    """The paper's conditions for the configured law (Assumption 2):

    (14), (19): the fully actuated blocks (28)-(33) are Hurwitz iff the gains are positive;
    (41): k_theta > max(k_px/k_dx, k_py/k_dy) ((20) applied to (39)-(40));
    (46): k_iz < min(1, 1 + (m d^2 - J)/(2 M d^2 + J)) k_pz k_dz when the law knows the bar
    mass; Theorem 5 generalised when it does not: k_iz sigma'(gamma) < min(c_z, c_theta)
    k_pz k_dz with sigma_iz (times the law's wind-up clamp) above g |m - m^|/(2M + m^).
    Each condition is also checked against Routh's table of its blocks.
    """
    return [*_gain_conditions(inp), *_integral_conditions(inp)]


def _gain_conditions(inp: CertInputs) -> list[Condition]:
    """(14), (19) on the fully actuated blocks; (41); the yaw damping's Routh bounds."""
    out: list[Condition] = []
    gains = (*inp.kp, *inp.kd)
    fa_blocks = analytic_blocks(
        replace(inp, law_bar_mass=inp.true_bar_mass, k_psi=0.0), False, False
    )
    fa_ok = all(is_hurwitz(a) for a in fa_blocks.values())
    c = Condition.make(
        "(14), (19) fully actuated blocks (28)-(33): gains > 0",
        min(gains),
        0.0,
        "lower",
        "min of k_p, k_d (x, y, z)",
    )
    out.append(replace(c, passed=c.passed and fa_ok))

    kt_bound = max(inp.kp[0] / inp.kd[0], inp.kp[1] / inp.kd[1])
    c = Condition.make(
        "(41) attitude inner loop: k_theta > max(k_px/k_dx, k_py/k_dy)",
        inp.attitude_gain,
        kt_bound,
        "lower",
        "1/s; blocks (39)-(40)",
    )
    out.append(c)
    if inp.k_psi != 0.0:
        lo, hi = yaw_damping_interval(inp)
        yaw = "yaw damping (beyond P&D): k_psi {} Routh bound of A_psi (39) with the term"
        if inp.k_psi < 0.0:
            out.append(Condition.make(yaw.format(">"), inp.k_psi, lo, "lower", "1/s"))
        out.append(Condition.make(yaw.format("<"), inp.k_psi, hi, "upper", "1/s"))
    return out


def _integral_conditions(inp: CertInputs) -> list[Condition]:
    """Without the integral, the PD's hold; with it, (46) or Theorem 5 generalised."""
    out: list[Condition] = []
    if inp.ki_z <= 0.0:
        a = _required_accel(inp)
        if a != 0.0:
            out.append(
                Condition.make(
                    "PD hold (no integral): k_pz sigma_pz > g |m - m^|/(2M + m^)",
                    inp.kp[2] * inp.sat_p[2],
                    abs(a),
                    "lower",
                    "m/s^2 (errata: with m^ = 0 the PD alone cannot hold the bar)",
                )
            )
        return out

    cz, cth = _vertical_factors(inp)
    a = _required_accel(inp)
    mh, m = inp.law_bar_mass, inp.true_bar_mass
    known = abs(mh - m) <= 1e-12 * max(m, 1.0)
    if not known:
        out.append(
            Condition.make(
                "Theorem 5 integral authority: w sigma_iz > g |m - m^|/(2M + m^)",
                inp.windup_fraction * inp.sat_iz,
                abs(a),
                "lower",
                f"m/s^2; m^ = {mh:g} kg, m = {m:g} kg, w = wind-up clamp",
            )
        )
        if not out[-1].passed:
            return out
    if known:
        bound = min(1.0, cth) * inp.kp[2] * inp.kd[2]
        name = "(46) integral gain: k_iz < min(1, 1 + (m d^2 - J)/(2 M d^2 + J)) k_pz k_dz"
        detail = "1/s^3; blocks (45)"
    else:
        _gamma, slope = steady_integral_prediction(inp)
        bound = min(cz, cth) * inp.kp[2] * inp.kd[2] / slope
        name = "Theorem 5 integral gain: k_iz sigma'(gamma) < min(c_z, c_theta) k_pz k_dz"
        detail = (
            f"1/s^3; law bar mass m^ = {mh:g} kg, sigma'(gamma) = {slope:.4f}, "
            f"c_z = {cz:.4f}, c_theta = {cth:.4f}"
        )
    out.append(Condition.make(name, inp.ki_z, bound, "upper", detail))
    return out
