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

`certify` returns both as a `Certificate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from groundstation.control.pid_law import (
    LawModel,
    PidGains,
    PidLaw,
    PidSaturation,
    PidState,
    sat_inv,
    sat_slope,
    setpoint_frame,
)
from groundstation.signals import Setpoint, SystemState
from sitl.model.rigid import RigidParams, RigidState, derivative, equilibrium

if TYPE_CHECKING:  # pragma: no cover
    from groundstation.config import Config, Mission

__all__ = [
    "HURWITZ_BOUND",
    "MOTIONS",
    "CertInputs",
    "Certificate",
    "ClosedLoop",
    "Condition",
    "Mode",
    "YawSuggestion",
    "analytic_blocks",
    "analytic_conditions",
    "analytic_eigenvalues",
    "assumption2_holds",
    "certify",
    "companion",
    "gamma3",
    "gamma4",
    "gamma5",
    "inputs_from_config",
    "is_hurwitz",
    "jacobian",
    "modes_from_jacobian",
    "numerical_modes",
    "routh_first_column",
    "simulate",
    "steady_integral_prediction",
    "suggest_k_psi",
    "yaw_damping_interval",
]

MOTIONS = ("z", "theta", "x", "delta", "y", "psi")
"""The motions of Remark 3, in the order of (27)."""

E3 = np.array([0.0, 0.0, 1.0])

Law = Callable[[RigidState, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""A law as a callable: (plant state, integral xi (2,)) -> (forces (2, 3) N, xi' (2,))."""
Plant = Callable[[float, RigidState, np.ndarray, RigidParams], RigidState]
"""A plant vector field with the signature of `sitl.model.rigid.derivative`."""


# --- inputs -------------------------------------------------------------------------------


@dataclass(frozen=True)
class CertInputs:
    """Everything the certificate depends on (SI units).

    System (as configured): gravity m/s^2, vehicle_masses (m1, m2) kg, cable_lengths
    (l1, l2) m, attachments (d1, d2) m, bar_inertia J kg m^2, attitude_gain k_theta 1/s of
    (36).  true_bar_mass: m, kg, the bar actually carried (the equilibrium is the one of
    this mass).  law_bar_mass: m^, kg, what the law (43) assumes.  Gains kp, kd (x, y, z)
    1/s^2, 1/s and ki_z 1/s^3; saturations sat_p m, sat_d m/s, sat_iz m/s^2;
    windup_fraction: the law's integral clamp (|sigma(k_iz xi)| <= w sigma_iz).  p_star,
    n_star: the set-point (m, horizontal unit vector) the loop is linearised at.
    """

    gravity: float = 9.81
    vehicle_masses: tuple[float, float] = (1.442, 1.442)
    cable_lengths: tuple[float, float] = (1.4, 1.4)
    attachments: tuple[float, float] = (1.0, -1.0)
    bar_inertia: float = 0.11
    attitude_gain: float = 6.0
    true_bar_mass: float = 0.33
    law_bar_mass: float = 0.0
    kp: tuple[float, float, float] = (2.9, 2.9, 1.0)
    kd: tuple[float, float, float] = (2.4, 2.4, 1.2)
    ki_z: float = 0.5
    k_psi: float = 0.0
    sat_p: tuple[float, float, float] = (1.0, 1.0, 0.5)
    sat_d: tuple[float, float, float] = (1.0, 1.0, 0.5)
    sat_iz: float = 5.0
    windup_fraction: float = 0.95
    p_star: tuple[float, float, float] = (0.0, 0.0, 0.4)
    n_star: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def rigid_params(self) -> RigidParams:
        """The plant with the true bar mass."""
        return RigidParams(
            gravity=self.gravity,
            bar_mass=self.true_bar_mass,
            bar_inertia=self.bar_inertia,
            vehicle_masses=self.vehicle_masses,
            cable_lengths=self.cable_lengths,
            attachments=self.attachments,
        )

    def law(self) -> PidLaw:
        """The law (43) as implemented, with the law's bar mass."""
        return PidLaw(
            PidGains(kp=self.kp, kd=self.kd, ki_z=self.ki_z, k_psi=self.k_psi),
            PidSaturation(p=self.sat_p, d=self.sat_d, i_z=self.sat_iz),
            LawModel(
                gravity=self.gravity,
                vehicle_masses=self.vehicle_masses,
                cable_lengths=self.cable_lengths,
                attachments=self.attachments,
                bar_mass=self.law_bar_mass,
            ),
            windup_fraction=self.windup_fraction,
        )

    def setpoint(self) -> Setpoint:
        return Setpoint(t=0.0, p=np.array(self.p_star, float), n=np.array(self.n_star, float))


def inputs_from_config(config: Config, mission: Mission | None = None) -> CertInputs:
    """The certificate's inputs from a setup: `system` and `controller` as configured, the
    true bar mass from `sim.bar_mass` (the bar actually carried), the set-point from the
    mission's first target (the paper's (0, 0, 0.4), e2 if no mission is given)."""
    s, c = config.system, config.controller
    p_star: tuple[float, float, float] = (0.0, 0.0, 0.4)
    n_star: tuple[float, float, float] = (0.0, 1.0, 0.0)
    if mission is not None and mission.targets:
        first = mission.targets[0]
        p_star = first.position if first.position is not None else p_star
        n_star = first.direction if first.direction is not None else n_star
    return CertInputs(
        gravity=s.gravity,
        vehicle_masses=s.vehicle_masses,
        cable_lengths=s.cable_lengths,
        attachments=s.attachments,
        bar_inertia=s.bar_inertia,
        attitude_gain=s.attitude_gain,
        true_bar_mass=config.sim.bar_mass,
        law_bar_mass=c.bar_mass,
        kp=c.gains.kp,
        kd=c.gains.kd,
        ki_z=c.gains.ki_z,
        k_psi=c.gains.k_psi,
        sat_p=c.saturation.p,
        sat_d=c.saturation.d,
        sat_iz=c.saturation.i_z,
        windup_fraction=min(c.windup_fraction, 0.999999),
        p_star=p_star,
        n_star=n_star,
    )  # type: ignore[arg-type]


# --- results ------------------------------------------------------------------------------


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


# --- Section V: companion matrices and Routh ---------------------------------------------


def companion(a: Sequence[float]) -> np.ndarray:
    """C_n(a) of (13): ones on the superdiagonal, -a in the last row; its characteristic
    polynomial is s^n + a_{n-1} s^{n-1} + ... + a_0."""
    coeffs = np.asarray(a, dtype=float)
    n = coeffs.size
    c = np.zeros((n, n))
    c[np.arange(n - 1), np.arange(1, n)] = 1.0
    c[-1, :] = -coeffs
    return c


def gamma3(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients (a0, a1, a2) of Gamma_3 (16): (p3 kp + p3 p2, p3 kd + p2, p3)."""
    _p1, p2, p3 = p
    kp, kd = k
    return (p3 * kp + p3 * p2, p3 * kd + p2, p3)


def gamma4(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients of Gamma_4 (17): (p1 kp, p1 kd, kp + p1 + p2, kd)."""
    p1, p2, _p3 = p
    kp, kd = k
    return (p1 * kp, p1 * kd, kp + p1 + p2, kd)


def gamma5(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients of Gamma_5 (18): p3 e + (p1 + p2) e_4, e = (p1 kp, p1 kd, kp+p1+p2, kd, 1)."""
    p1, p2, p3 = p
    kp, kd = k
    e = (p1 * kp, p1 * kd, kp + p1 + p2, kd, 1.0)
    return tuple(p3 * ei + (p1 + p2) * (i == 3) for i, ei in enumerate(e))


def routh_first_column(a: Sequence[float]) -> np.ndarray:
    """First column of the Routh table of s^n + a_{n-1} s^{n-1} + ... + a_0 ((19) in general).

    A zero pivot yields -inf/nan entries (not Hurwitz)."""
    poly = [1.0, *reversed([float(x) for x in a])]
    n = len(poly)
    rows = [poly[0::2], poly[1::2]]
    width = len(rows[0])
    rows = [r + [0.0] * (width - len(r)) for r in rows]
    for _ in range(n - 2):
        r1, r2 = rows[-2], rows[-1]
        if r2[0] == 0.0:
            rows.append([-math.inf] * width)
            break
        nxt = [(r2[0] * r1[j + 1] - r1[0] * r2[j + 1]) / r2[0] for j in range(width - 1)]
        rows.append([*nxt, 0.0])
    return np.array([r[0] for r in rows[:n]])


def is_hurwitz(a: Sequence[float]) -> bool:
    """C_n(a) Hurwitz by Routh's criterion: the first column all positive."""
    col = routh_first_column(a)
    return bool(np.all(np.isfinite(col)) and np.all(col > 0.0))


# --- analytic blocks (Assumption 2) ------------------------------------------------------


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


# --- the closed loop in minimal coordinates ----------------------------------------------


def pid_law_callable(law: PidLaw, sp: Setpoint) -> Law:
    """The implemented law (43) as a `Law`: force from `PidLaw.step` (dt = 0, integral
    frozen, so only the force is evaluated) and xi' = e3^T (p_i* - p_i) (errata sign)."""

    def f(state: RigidState, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = SystemState(
            t=0.0,
            capture_time=0.0,
            p=state.p,
            v=state.v,
            n=state.n,
            omega=state.omega,
            p_uav=state.p_uav,
            v_uav=state.v_uav,
            yaw_uav=np.zeros(2),
            cable_dirs=np.zeros((2, 3)),
            valid=True,
        )
        _, out = law.step(PidState(xi=np.asarray(xi, float)), x, sp, 0.0, integrate=False)
        return out.force, -out.position_error[:, 2]

    return f


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is slow on single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _unit(base: np.ndarray, basis: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The unit vector sqrt(1 - |a|^2) base + basis a (a chart of S^2 about base)."""
    return math.sqrt(max(1.0 - float(a @ a), 0.0)) * base + basis @ a


def _tangent(nu: np.ndarray, base: np.ndarray, basis: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The vector perpendicular to nu whose components along `basis` are w."""
    t = basis @ w
    return t - (nu @ t) / (nu @ base) * base


class ClosedLoop:
    """Rigid plant + attitude loop (35)-(36) + law, in 24 minimal coordinates about the
    set-point's hanging pose (fewer without the attitude loop or the integral).

    q = (R^T p, R^T v, B_n^T n, B_n^T omega, B_h^T n_1, B_h^T omega_1, B_h^T n_2,
    B_h^T omega_2, [B_h^T r_1, B_h^T r_2], [xi_1, xi_2]) with R = [n*, S(e3) n*, e3] (Remark 1),
    B_n = R[:, 1:3] (tangent to n*), B_h = R[:, 0:2] (tangent to e3). The map q -> state is an
    exact chart of the constraint set (1) (the cable lengths, n^T omega = 0, |r_i| = 1 hold by
    construction), so no projection and no Section VI term is needed.
    """

    def __init__(
        self,
        inp: CertInputs,
        attitude_loop: bool = True,
        integral: bool | None = None,
        law: Law | None = None,
        plant: Plant | None = None,
    ) -> None:
        self.inp = inp
        self.params = inp.rigid_params()
        self.attitude_loop = attitude_loop
        self.integral = inp.ki_z > 0.0 if integral is None else integral
        self.pid = inp.law()
        self.sp = inp.setpoint()
        self.law = law or pid_law_callable(self.pid, self.sp)
        self.plant = plant or derivative
        self.R = setpoint_frame(np.asarray(inp.n_star, float))
        self.n_star = self.R[:, 0]
        self.Bn = self.R[:, 1:3]
        self.Bh = self.R[:, 0:2]
        self.d = np.asarray(inp.attachments, float)
        self.l = np.asarray(inp.cable_lengths, float)
        self.size = 18 + 4 * attitude_loop + 2 * self.integral

    # chart ---------------------------------------------------------------------------------
    def to_state(self, q: np.ndarray) -> tuple[RigidState, np.ndarray, np.ndarray]:
        """q -> (plant state, thrust directions r (2, 3), xi (2,))."""
        R, Bn, Bh, d, ell = self.R, self.Bn, self.Bh, self.d, self.l
        p, v = R @ q[0:3], R @ q[3:6]
        n = _unit(self.n_star, Bn, q[6:8])
        w = _tangent(n, self.n_star, Bn, q[8:10])
        pu, vu = np.empty((2, 3)), np.empty((2, 3))
        for i, k in enumerate((10, 14)):
            ni = _unit(E3, Bh, q[k : k + 2])
            wi = _tangent(ni, E3, Bh, q[k + 2 : k + 4])
            pu[i] = p + d[i] * n + ell[i] * ni
            vu[i] = v + d[i] * _cross(w, n) + ell[i] * _cross(wi, ni)
        k = 18
        if self.attitude_loop:
            r = np.stack([_unit(E3, Bh, q[k : k + 2]), _unit(E3, Bh, q[k + 2 : k + 4])])
            k += 4
        else:
            r = np.tile(E3, (2, 1))
        xi = q[k : k + 2].copy() if self.integral else np.zeros(2)
        return RigidState(p=p, v=v, n=n, omega=w, p_uav=pu, v_uav=vu), r, xi

    def to_minimal(self, state: RigidState, r: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """The inverse chart: (state, r, xi) -> q."""
        R, Bn, Bh = self.R, self.Bn, self.Bh
        parts = [R.T @ state.p, R.T @ state.v, Bn.T @ state.n, Bn.T @ state.omega]
        for i in (0, 1):
            ni = (state.p_uav[i] - state.p - self.d[i] * state.n) / self.l[i]
            rel = state.v_uav[i] - state.v - self.d[i] * _cross(state.omega, state.n)
            parts += [Bh.T @ ni, Bh.T @ (_cross(ni, rel) / self.l[i])]
        if self.attitude_loop:
            parts += [Bh.T @ r[0], Bh.T @ r[1]]
        if self.integral:
            parts.append(np.asarray(xi, float))
        return np.concatenate(parts)

    # vector field --------------------------------------------------------------------------
    def rate(self, q: np.ndarray) -> np.ndarray:
        """q' of the closed loop: plant (6)-(7) with forces (u_i^T r_i) r_i (35), r_i' of
        (36), xi' of the law; mapped through the derivative of the inverse chart."""
        state, r, xi = self.to_state(q)
        u, xi_dot = self.law(state, xi)
        u = np.asarray(u, float)
        if self.attitude_loop:
            f = np.einsum("ij,ij->i", u, r)[:, None] * r
            uh = u / np.linalg.norm(u, axis=1, keepdims=True)
            r_dot = self.inp.attitude_gain * (uh - np.einsum("ij,ij->i", uh, r)[:, None] * r)
        else:
            f, r_dot = u, None
        z = self.plant(0.0, state, f, self.params)
        R, Bn, Bh = self.R, self.Bn, self.Bh
        n, w, n_dot, w_dot = state.n, state.omega, z.n, z.omega
        parts = [R.T @ z.p, R.T @ z.v, Bn.T @ n_dot, Bn.T @ w_dot]
        for i in (0, 1):
            di, li = self.d[i], self.l[i]
            ni = (state.p_uav[i] - state.p - di * n) / li
            rel = state.v_uav[i] - state.v - di * _cross(w, n)
            ni_dot = rel / li
            rel_dot = z.v_uav[i] - z.v - di * (_cross(w_dot, n) + _cross(w, n_dot))
            wi_dot = (_cross(ni_dot, rel) + _cross(ni, rel_dot)) / li
            parts += [Bh.T @ ni_dot, Bh.T @ wi_dot]
        if self.attitude_loop:
            parts += [Bh.T @ r_dot[0], Bh.T @ r_dot[1]]
        if self.integral:
            parts.append(np.asarray(xi_dot, float))
        return np.concatenate(parts)

    # equilibrium ---------------------------------------------------------------------------
    def equilibrium(self, tol: float = 1e-10) -> np.ndarray:
        """q* of the TRUE bar mass: the bar hanging at p* along n*, cables and thrust vertical,
        xi* = the law's steady integral (Theorem 5, generalised); refined by Newton steps on
        the numerical Jacobian if the residual is not already below tol (e.g. no integral
        and a wrong law mass: the PD's offset equilibrium). ValueError if none is found."""
        state, _forces = equilibrium(self.params, np.asarray(self.inp.p_star), self.n_star)
        xi = np.zeros(2)
        if self.integral:
            xi = np.asarray(self.pid.steady_integral(self.inp.true_bar_mass), float)
        q = self.to_minimal(state, np.tile(E3, (2, 1)), xi)
        for _ in range(20):
            res = self.rate(q)
            if not np.all(np.isfinite(res)):
                break
            if np.max(np.abs(res)) < tol:
                return q
            try:
                q = q - np.linalg.solve(jacobian(self.rate, q), res)
            except np.linalg.LinAlgError:
                break
        raise ValueError("no equilibrium of the closed loop near the set-point's hanging pose")

    def motion_transform(self) -> tuple[np.ndarray, dict[str, list[int]]]:
        """T with rows the motion coordinates (Remark 3) in terms of q, and each motion's rows.

        z: (p_z, v_z, xi1+xi2); theta: (n_z, omega_y, xi1-xi2); x: (p_x, v_x, sums over the
        cables of n_ix, omega_iy, r_ix); delta: differences of those; y: (p_y, v_y, sums of
        n_iy, omega_ix, r_iy); psi: (n_y, omega_z, differences of those) -- all components in
        the set-point frame R."""
        cols: dict[str, list[dict[int, float]]] = {k: [] for k in MOTIONS}
        cols["z"] += [{2: 1.0}, {5: 1.0}]
        cols["theta"] += [{7: 1.0}, {8: 1.0}]
        cols["x"] += [{0: 1.0}, {3: 1.0}]
        cols["y"] += [{1: 1.0}, {4: 1.0}]
        cols["psi"] += [{6: 1.0}, {9: 1.0}]
        pairs_x = [(10, 14), (13, 17)]
        pairs_y = [(11, 15), (12, 16)]
        k = 18
        if self.attitude_loop:
            pairs_x.append((k, k + 2))
            pairs_y.append((k + 1, k + 3))
            k += 4
        for a, b in pairs_x:
            cols["x"].append({a: 1.0, b: 1.0})
            cols["delta"].append({a: 1.0, b: -1.0})
        for a, b in pairs_y:
            cols["y"].append({a: 1.0, b: 1.0})
            cols["psi"].append({a: 1.0, b: -1.0})
        if self.integral:
            cols["z"].append({k: 1.0, k + 1: 1.0})
            cols["theta"].append({k: 1.0, k + 1: -1.0})
        rows: list[np.ndarray] = []
        groups: dict[str, list[int]] = {}
        for mname in MOTIONS:
            groups[mname] = list(range(len(rows), len(rows) + len(cols[mname])))
            for entry in cols[mname]:
                row = np.zeros(self.size)
                for j, s in entry.items():
                    row[j] = s
                rows.append(row)
        return np.array(rows), groups


def jacobian(
    f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, h: float = 1e-3, richardson: bool = True
) -> np.ndarray:
    """Df(q) by central differences with one Richardson step, (4 D(h/2) - D(h))/3: error
    O(h^4) ~ 1e-12 for h = 1e-3 on the closed loop's scales, round-off ~ 1e-13. Without
    `richardson`: D(h/2) alone, half the evaluations, error O(h^2) ~ 1e-6."""
    q = np.asarray(q, float)
    n = q.size
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        if not richardson:
            cols.append((f(q + 0.5 * h * e) - f(q - 0.5 * h * e)) / h)
            continue
        d1 = (f(q + h * e) - f(q - h * e)) / (2 * h)
        d2 = (f(q + 0.5 * h * e) - f(q - 0.5 * h * e)) / h
        cols.append((4.0 * d2 - d1) / 3.0)
    return np.column_stack(cols)


def modes_from_jacobian(
    A: np.ndarray, T: np.ndarray, groups: dict[str, list[int]], block_tol: float = 1e-7
) -> tuple[list[Mode], bool]:
    """Eigenvalues of A grouped by motion. In the motion coordinates (T A T^-1) the loop is
    block diagonal under Assumption 2: then each block's eigenvalues are its motion's
    (exact). Otherwise every eigenvector goes to the motion holding the largest part of its
    norm in the motion coordinates. Returns (modes, block_diagonal)."""
    At = T @ A @ np.linalg.inv(T)
    mask = np.zeros_like(At, dtype=bool)
    for idx in groups.values():
        mask[np.ix_(idx, idx)] = True
    off = np.max(np.abs(At[~mask])) if (~mask).any() else 0.0
    modes: list[Mode] = []
    if off <= block_tol * max(1.0, np.max(np.abs(At))):
        for mname, idx in groups.items():
            for lam in np.linalg.eigvals(At[np.ix_(idx, idx)]):
                modes.append(Mode.of(mname, lam))
        return modes, True
    lams, vecs = np.linalg.eig(At)
    for lam, vec in zip(lams, vecs.T, strict=True):
        share = {mname: float(np.sum(np.abs(vec[idx]) ** 2)) for mname, idx in groups.items()}
        modes.append(Mode.of(max(share, key=share.__getitem__), lam))
    return modes, False


def numerical_modes(loop: ClosedLoop) -> tuple[list[Mode], np.ndarray, np.ndarray]:
    """(modes, Jacobian A, q*) of the closed loop at its equilibrium."""
    q_star = loop.equilibrium()
    A = jacobian(loop.rate, q_star)
    T, groups = loop.motion_transform()
    modes, _ = modes_from_jacobian(A, T, groups)
    return modes, A, q_star


# --- the certificate ---------------------------------------------------------------------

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


# --- the yaw damping's gain (beyond P&D) ------------------------------------------------


@dataclass(frozen=True)
class YawSuggestion:
    """`suggest_k_psi`'s answer (1/s). k_psi: the suggested gain.  slowest: the loop's
    slowest mode there; paper: at k_psi = 0.  yaw: the slowest psi mode there.  plateau:
    (lo, hi), the gains whose slowest mode is within `rtol` of the fastest reachable.
    unstable_end: the smallest gain (numerical, to 1e-4) whose loop is not Hurwitz, None if
    none below `k_max`.  analytic_end: `yaw_damping_interval`'s upper end (Assumption 2)."""

    k_psi: float
    slowest: Mode
    paper: Mode
    yaw: Mode | None
    plateau: tuple[float, float]
    unstable_end: float | None
    analytic_end: float | None
    evaluated: int

    @property
    def speedup(self) -> float:
        """How many times faster the slowest mode decays than with k_psi = 0."""
        return self.slowest.eigenvalue.real / self.paper.eigenvalue.real

    @property
    def margin(self) -> float | None:
        """unstable_end / k_psi (above 1: the suggested gain is stable)."""
        return None if self.unstable_end is None else self.unstable_end / self.k_psi


def suggest_k_psi(
    inp: CertInputs, points: int = 48, k_max: float = 32.0, rtol: float = 1e-3
) -> YawSuggestion:
    """Sweep k_psi on the numerical linearisation (`numerical_modes`) and suggest the gain
    that makes the loop's slowest mode fastest.

    The unstable end is bracketed by doubling from 1/4 and bisected. Once the yaw mode is
    faster than every other motion the slowest mode is one k_psi does not touch (the z pair
    for the paper's system), so the best value is a plateau: the suggestion is its middle
    (rounded to 0.01 1/s), the gain farthest from both gains where yaw is the slowest mode
    again, which leaves margin for what the linearisation omits (estimator lag, latency).
    Where the optimum is a single gain the plateau shrinks to it. ValueError if the loop is
    not Hurwitz at k_psi = 0 or has no equilibrium."""
    evals = 0

    def modes_at(k: float) -> list[Mode]:
        nonlocal evals
        evals += 1
        return numerical_modes(ClosedLoop(replace(inp, k_psi=k)))[0]

    def slowest(modes: list[Mode], motion: str | None = None) -> Mode | None:
        picked = [md for md in modes if motion is None or md.motion == motion]
        return max(picked, key=lambda md: md.eigenvalue.real) if picked else None

    def rate(k: float) -> float:
        return slowest(modes_at(k)).eigenvalue.real  # type: ignore[union-attr]

    paper = slowest(modes_at(0.0))
    if paper is None or paper.eigenvalue.real >= -1e-9:
        raise ValueError("the loop is not Hurwitz at k_psi = 0: certify the other gains first")
    end: float | None = None
    lo, hi = 0.0, 0.25
    while hi <= k_max:
        if rate(hi) >= -1e-9:
            end = hi
            break
        lo, hi = hi, 2.0 * hi
    if end is not None:
        while hi - lo > 1e-4 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rate(mid) < -1e-9 else (lo, mid)
        end = hi
    top = lo if end is None else end
    grid = [top * j / points for j in range(points)]
    rates = [rate(k) for k in grid]
    best = min(rates)
    level = best + rtol * abs(best)
    inside = [j for j, r in enumerate(rates) if r <= level]
    j0, j1 = inside[0], inside[-1]

    def edge(a: float, b: float) -> float:  # r(a) and r(b) on either side of level
        ra = rate(a) <= level
        for _ in range(20):
            mid = 0.5 * (a + b)
            if (rate(mid) <= level) == ra:
                a = mid
            else:
                b = mid
        return 0.5 * (a + b)

    left = edge(grid[j0 - 1], grid[j0]) if j0 > 0 else 0.0
    right = edge(grid[j1], grid[j1 + 1]) if j1 + 1 < points else top
    k = round(0.5 * (left + right), 2) or 0.01
    modes = modes_at(k)
    analytic = yaw_damping_interval(inp)[1] if assumption2_holds(inp) else None
    return YawSuggestion(
        k_psi=k,
        slowest=slowest(modes),  # type: ignore[arg-type]
        paper=paper,
        yaw=slowest(modes, "psi"),
        plateau=(left, right),
        unstable_end=end,
        analytic_end=analytic,
        evaluated=evals,
    )


# --- nonlinear simulation (for the tests' confirmation) ----------------------------------


def simulate(
    loop: ClosedLoop, q0: np.ndarray, t_end: float, dt: float = 0.01, every: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the nonlinear closed loop q' = loop.rate(q) with fixed-step RK4 (the
    coordinates are an exact chart, so nothing drifts off the constraint set). Returns
    (t, q) sampled every `every` steps; stops early if the state leaves the chart (a unit
    vector tilts past ~64 degrees from its reference) or stops being finite."""
    q = np.asarray(q0, float).copy()
    ts, qs = [0.0], [q.copy()]
    steps = round(t_end / dt)
    f = loop.rate
    unit_slots = [slice(6, 8), slice(10, 12), slice(14, 16)]
    if loop.attitude_loop:
        unit_slots += [slice(18, 20), slice(20, 22)]
    for k in range(1, steps + 1):
        k1 = f(q)
        k2 = f(q + 0.5 * dt * k1)
        k3 = f(q + 0.5 * dt * k2)
        k4 = f(q + dt * k3)
        q = q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        bad = not np.all(np.isfinite(q)) or any(float(q[s] @ q[s]) > 0.81 for s in unit_slots)
        if k % every == 0 or bad:
            ts.append(k * dt)
            qs.append(q.copy())
        if bad:
            break
    return np.array(ts), np.array(qs)
