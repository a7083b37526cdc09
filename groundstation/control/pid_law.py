"""The saturated PID law of Pereira & Dimarogonas: (9)-(11) with the integral action (43).

Per vehicle i (0 = uav1, 1 = uav2), with j the other vehicle,

    u_i = u_i* + R u_i^pd + (m_i + s_i m^) e3 sigma(k_iz xi_i, sigma_iz),           (11), (43)
    u_i* = (m_i + s_i m^) g e3,   s_i = d_j / (d_j - d_i),                           (9)
    u_i^pd = -[ m_i (k_px sigma(e_x, sigma_px) + k_dx sigma(f_x, sigma_dx)),
                m_i (k_py sigma(e_y, sigma_py) + k_dy sigma(f_y, sigma_dy)),
                (m_i + s_i m^)(k_pz sigma(e_z, sigma_pz) + k_dz sigma(f_z, sigma_dz)) ]   (10)
    e = R^T (p_i - p_i*),  f = R^T (v_i - v_i*),  R = [n*, S(e3) n*, e3]               Remark 1
    xi_i' = e3^T (p_i* - p_i)                                          (42), sign per errata

m^ is the bar mass the law assumes (`LawModel.bar_mass`; the paper flew with m^ = 0) and s_i
is vehicle i's share of the bar's weight, which is 1/2 for the paper's d1 = -d2 (then
m_i + s_i m^ is the paper's m_i + m/2). Remark 1 is applied as the errata say: errors are
taken in the set-point frame R and the PD force is rotated back with R, so the x row of (10)
acts along n* and the y row along e3 x n*. The vehicle set-points are
p_i* = p* + d_i n* + l_i e3 (Remark 1, (8)) and v_i* = v* + d_i dn*/dt (zero for a still
set-point). Beyond P&D, `gains.k_psi` > 0 adds the bar-yaw damping of `PidLaw.yaw_damping`
(docs/control.md); 0, the default, is the paper's law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.control.setpoints import SetpointRate
from groundstation.signals import ControlOutput, Setpoint, SystemState

__all__ = [
    "EXPERIMENT_GAINS",
    "EXPERIMENT_SATURATION",
    "LawModel",
    "PidGains",
    "PidLaw",
    "PidSaturation",
    "PidState",
    "bar_shares",
    "sat",
    "sat_inv",
    "sat_slope",
    "setpoint_frame",
]

E3 = np.array([0.0, 0.0, 1.0])


def sat(x: np.ndarray | float, bound: np.ndarray | float) -> np.ndarray | float:
    """sigma(x, b) = b x / sqrt(b^2 + x^2), in (-b, b) (Notation)."""
    return bound * x / np.sqrt(bound * bound + x * x)


def _sat(x: float, bound: float) -> float:
    """`sat` of plain floats."""
    return bound * x / math.sqrt(bound * bound + x * x)


def _floats(a: np.ndarray) -> list:
    """An array (or sequence) as nested lists of plain floats (cheap for float arrays)."""
    return np.asarray(a, dtype=float).tolist()


def _add3(a: tuple, b: tuple) -> tuple[float, float, float]:
    """a + b for 3-tuples of floats."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sat_inv(y: np.ndarray | float, bound: np.ndarray | float) -> np.ndarray | float:
    """sigma^{-1}(y, b) = b y / sqrt(b^2 - y^2) for |y| < b (Notation); ValueError else."""
    if np.any(np.abs(y) >= bound):
        raise ValueError(f"sat_inv: |{y}| is not below the bound {bound}")
    return bound * y / np.sqrt(bound * bound - y * y)


def sat_slope(x: np.ndarray | float, bound: np.ndarray | float) -> np.ndarray | float:
    """sigma'(x, b) = b^3 / (b^2 + x^2)^{3/2}, in (0, 1] (used by Theorem 5)."""
    return bound**3 / (bound * bound + x * x) ** 1.5


@dataclass(frozen=True)
class PidGains:
    """kp: (x, y, z) 1/s^2, kd: (x, y, z) 1/s of (10); ki_z: 1/s^3 of (43). The x, y entries
    act along n* and e3 x n* (Remark 1). k_psi: 1/s, the bar-yaw damping beyond P&D
    (`PidLaw.yaw_damping`; 0, the default, is the paper's law)."""

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]
    ki_z: float
    k_psi: float = 0.0


@dataclass(frozen=True)
class PidSaturation:
    """p: (x, y, z) m, d: (x, y, z) m/s of (10); i_z: m/s^2, the integral's bound in (43)."""

    p: tuple[float, float, float]
    d: tuple[float, float, float]
    i_z: float


@dataclass(frozen=True)
class LawModel:
    """What the law knows of the system. gravity: m/s^2.  vehicle_masses: (m_1, m_2) kg.
    cable_lengths: (l_1, l_2) m.  attachments: (d_1, d_2) m along n from the bar's centre of
    mass, of opposite signs.  bar_mass: kg, the bar mass m^ THE LAW assumes (the paper flew
    with 0 and let the integral find the weight)."""

    gravity: float
    vehicle_masses: tuple[float, float]
    cable_lengths: tuple[float, float]
    attachments: tuple[float, float]
    bar_mass: float


@dataclass(frozen=True)
class PidState:
    """xi: (2,) the integral states xi_i of (42), m s."""

    xi: np.ndarray


EXPERIMENT_GAINS = PidGains(kp=(2.9, 2.9, 1.0), kd=(2.4, 2.4, 1.2), ki_z=0.5)
"""The gains flown in P&D Section X."""
EXPERIMENT_SATURATION = PidSaturation(p=(1.0, 1.0, 0.5), d=(1.0, 1.0, 0.5), i_z=5.0)
"""The saturations flown in P&D Section X."""


def bar_shares(attachments: tuple[float, float]) -> np.ndarray:
    """(s_1, s_2), s_i = d_j / (d_j - d_i): the fraction of the bar's weight vehicle i holds at
    the equilibrium (9); (1/2, 1/2) for d1 = -d2. ValueError unless d1, d2 bracket the centre
    of mass (d1 d2 <= 0, d1 != d2), the case where both cables pull."""
    d1, d2 = (float(d) for d in attachments)
    if d1 == d2 or d1 * d2 > 0.0:
        raise ValueError(f"attachments {attachments!r} must lie on both sides of the bar's CoM")
    return np.array([d2 / (d2 - d1), d1 / (d1 - d2)])


def setpoint_frame(n_star: np.ndarray) -> np.ndarray:
    """R = [n*, S(e3) n*, e3] of Remark 1 (n* horizontal, normalised here)."""
    n = np.array([n_star[0], n_star[1], 0.0], dtype=float)
    n /= np.linalg.norm(n)
    return np.column_stack((n, np.cross(E3, n), E3))


class PidLaw:
    """The law (43) for both vehicles; `step` is pure (returns the new `PidState`).

    windup_fraction: the integral is clamped so |sigma(k_iz xi_i)| <= windup_fraction
    sigma_iz (it then stops integrating outward, keeps integrating inward).
    integrand_bound: m, optional; when set the integrand is saturated,
    xi_i' = sigma(e3^T(p_i* - p_i), integrand_bound). sigma'(0) = 1, so the Jacobians (44)-(45)
    and Theorems 4-5 are unchanged, but a large height error (a bar that starts heavier than
    the integral holds) no longer winds the integral up faster than the loop can follow
    (docs/control.md). None (the default) is the paper's (42).
    """

    def __init__(
        self,
        gains: PidGains,
        saturation: PidSaturation,
        model: LawModel,
        windup_fraction: float = 0.95,
        integrand_bound: float | None = None,
    ) -> None:
        if not 0.0 < windup_fraction < 1.0:
            raise ValueError("windup_fraction must be in (0, 1)")
        if integrand_bound is not None and integrand_bound <= 0.0:
            raise ValueError("integrand_bound must be positive (or None)")
        if min(model.vehicle_masses) <= 0.0 or min(model.cable_lengths) <= 0.0:
            raise ValueError("vehicle masses and cable lengths must be positive")
        if model.bar_mass < 0.0 or gains.ki_z < 0.0 or saturation.i_z <= 0.0:
            raise ValueError("bar_mass and ki_z must be >= 0, i_z > 0")
        if not math.isfinite(gains.k_psi):
            raise ValueError("k_psi must be finite")
        self.gains = gains
        self.saturation = saturation
        self.model = model
        self.windup_fraction = windup_fraction
        self.integrand_bound = integrand_bound
        self._shares = bar_shares(model.attachments)
        self._m = np.asarray(model.vehicle_masses, dtype=float)
        self._mz = self._m + self._shares * model.bar_mass  # m_i + s_i m^
        self._d = np.asarray(model.attachments, dtype=float)
        self._l = np.asarray(model.cable_lengths, dtype=float)
        self._kp = np.asarray(gains.kp, dtype=float)
        self._kd = np.asarray(gains.kd, dtype=float)
        self._sp = np.asarray(saturation.p, dtype=float)
        self._sd = np.asarray(saturation.d, dtype=float)
        # the same as plain floats for `step`
        self._m_f, self._mz_f = self._m.tolist(), self._mz.tolist()
        self._d_f, self._l_f = self._d.tolist(), self._l.tolist()
        self._kp_f, self._kd_f = self._kp.tolist(), self._kd.tolist()
        self._sp_f, self._sd_f = self._sp.tolist(), self._sd.tolist()
        # |xi| <= xi_max  <=>  |sigma(k_iz xi)| <= windup_fraction sigma_iz
        if gains.ki_z > 0.0:
            self.xi_max = float(sat_inv(windup_fraction * saturation.i_z, saturation.i_z)) / (
                gains.ki_z
            )
        else:
            self.xi_max = 0.0

    # -- set-points ---------------------------------------------------------------------
    def vehicle_setpoints(self, sp: Setpoint) -> np.ndarray:
        """(2, 3) p_i* = p* + d_i n* + l_i e3 (Remark 1 applied to (8))."""
        n = setpoint_frame(sp.n)[:, 0]
        p = np.asarray(sp.p, dtype=float)
        return p[None, :] + self._d[:, None] * n[None, :] + self._l[:, None] * E3[None, :]

    def vehicle_velocity_setpoints(self, rate: SetpointRate | None) -> np.ndarray:
        """(2, 3) v_i* = v* + d_i dn*/dt; zeros without a rate (a still set-point)."""
        if rate is None:
            return np.zeros((2, 3))
        return (
            np.asarray(rate.v, dtype=float)[None, :]
            + self._d[:, None] * np.asarray(rate.n_dot, dtype=float)[None, :]
        )

    def feedforward(self) -> np.ndarray:
        """(2, 3) u* of (9): (m_i + s_i m^) g e3, with the law's bar mass m^."""
        return (self._mz * self.model.gravity)[:, None] * E3[None, :]

    # -- integral -----------------------------------------------------------------------
    def steady_integral(self, true_bar_mass: float, thrust_factor: float = 1.0) -> np.ndarray:
        """(2,) the xi that holds the bar at rest at the set-point (Theorem 5, generalised).

        At rest the PD part is zero and vehicle i must be commanded
        (m_i + s_i m) g / thrust_factor (thrust_factor: delivered / commanded force, 1 when
        nominal, < 1 e.g. with a sagging battery), so
        (m_i + s_i m^)(g + sigma(k_iz xi_i)) = (m_i + s_i m) g / thrust_factor. For m^ = 0 and
        thrust_factor = 1 this is xi_i = gamma / k_iz, gamma = sigma^{-1}(g s_i m / m_i),
        i.e. sigma^{-1}(g m / 2M) for the paper's symmetric case (errata: positive sign).
        ValueError if the integral's bound cannot supply it (Theorem 5's sigma_iz > g m/2M).
        """
        if thrust_factor <= 0.0 or true_bar_mass < 0.0:
            raise ValueError("thrust_factor must be > 0 and the bar mass >= 0")
        g = self.model.gravity
        need = (self._m + self._shares * true_bar_mass) * g / thrust_factor
        accel = need / self._mz - g
        if self.gains.ki_z <= 0.0:
            raise ValueError("steady_integral needs ki_z > 0")
        return np.asarray(sat_inv(accel, self.saturation.i_z), dtype=float) / self.gains.ki_z

    def initial_state(self, xi0: np.ndarray | None = None) -> PidState:
        """xi = xi0 (e.g. `steady_integral` of a known bar mass) or zeros, clamped to the
        anti-windup bound."""
        xi = np.zeros(2) if xi0 is None else np.asarray(xi0, dtype=float).reshape(2)
        return PidState(xi=np.clip(xi, -self.xi_max, self.xi_max))

    # -- the law ------------------------------------------------------------------------
    def step(
        self,
        state: PidState,
        x: SystemState,
        sp: Setpoint,
        dt: float,
        integrate: bool = True,
        rate: SetpointRate | None = None,
    ) -> tuple[PidState, ControlOutput]:
        """The force (43) at x with the current xi, and xi advanced by forward Euler over dt.

        `ControlOutput.integral` is the xi the force used (the state before the update).
        The integral is frozen when `integrate` is False (the supervisor's hold), when x is
        not valid, or when its error is not finite; otherwise
        xi <- clip(xi + dt e3^T(p_i* - p_i), -xi_max, xi_max).
        `rate` (optional) gives v_i* for a moving set-point. With `integrand_bound` the
        increment is dt sigma(e3^T(p_i* - p_i), integrand_bound).
        """
        if dt < 0.0:
            raise ValueError("dt must be >= 0")
        # Plain float arithmetic on 3-vectors (the same operations as vehicle_setpoints,
        # setpoint_frame and the matrix products R^T e, R u; numpy costs ~us per 3-vector).
        n0, n1, _ = _floats(sp.n)
        nn = math.sqrt(n0 * n0 + n1 * n1)
        nx, ny = n0 / nn, n1 / nn  # R = [n, e3 x n, e3], e3 x n = (-ny, nx, 0)
        px, py, pz = _floats(sp.p)
        if rate is None:
            vx = vy = vz = ndx = ndy = ndz = 0.0
            moving = False
        else:
            vx, vy, vz = _floats(rate.v)
            ndx, ndy, ndz = _floats(rate.n_dot)
            moving = True
        p_uav = _floats(x.p_uav)
        v_uav = _floats(x.v_uav)
        xi = _floats(state.xi)
        kpx, kpy, kpz = self._kp_f
        kdx, kdy, kdz = self._kd_f
        spx, spy, spz = self._sp_f
        sdx, sdy, sdz = self._sd_f
        g = self.model.gravity
        ki, iz = self.gains.ki_z, self.saturation.i_z
        force, e_pos, e_vel, rate_xi = [], [], [], []
        for i in (0, 1):
            d, l_i, m, mz = self._d_f[i], self._l_f[i], self._m_f[i], self._mz_f[i]
            pi, vi = p_uav[i], v_uav[i]
            ex, ey, ez = pi[0] - (px + d * nx), pi[1] - (py + d * ny), pi[2] - (pz + l_i)
            if moving:
                fx, fy, fz = vi[0] - (vx + d * ndx), vi[1] - (vy + d * ndy), vi[2] - (vz + d * ndz)
            else:
                fx, fy, fz = vi
            # R^T (p_i - p_i*) and R^T (v_i - v_i*), then u_i^pd of (10) in the set-point frame
            ea, eb = ex * nx + ey * ny, ey * nx - ex * ny
            fa, fb = fx * nx + fy * ny, fy * nx - fx * ny
            a = -m * (kpx * _sat(ea, spx) + kdx * _sat(fa, sdx))
            b = -m * (kpy * _sat(eb, spy) + kdy * _sat(fb, sdy))
            c = -mz * (kpz * _sat(ez, spz) + kdz * _sat(fz, sdz))
            lift = mz * _sat(ki * xi[i], iz)
            force.append((a * nx - b * ny, a * ny + b * nx, (mz * g + c) + lift))  # R u^pd + ...
            e_pos.append((ex, ey, ez))
            e_vel.append((fx, fy, fz))
            rate_xi.append(-ez if self.integrand_bound is None else _sat(-ez, self.integrand_bound))
        if self.gains.k_psi != 0.0:  # beyond P&D: damp the bar's yaw swing (docs/control.md)
            force = [_add3(f, u) for f, u in zip(force, self.yaw_damping(x, sp, rate), strict=True)]
        xi_next = state.xi
        if integrate and x.valid and all(math.isfinite(r) for r in rate_xi):
            lim = self.xi_max
            xi_next = np.array([min(max(xi[i] + dt * rate_xi[i], -lim), lim) for i in (0, 1)])
        out = ControlOutput(
            t=x.t,
            force=np.array(force),
            integral=np.array(xi),
            position_error=np.array(e_pos),
            velocity_error=np.array(e_vel),
        )
        return PidState(xi=xi_next), out

    def yaw_damping(
        self, x: SystemState, sp: Setpoint, rate: SetpointRate | None = None
    ) -> list[tuple[float, float, float]]:
        """Beyond P&D: the force added to vehicle i's u_i of (43) to damp the bar's yaw swing,

            u_i^psi = k_psi m_i sigma(d_i e3^T (omega - omega*), sigma_dy) (e3 x n),

        saturated like the y row of (10): d_i e3^T omega is the tangential speed (m/s) of the
        bar's attachment point i, with omega and n the estimator's; omega* = n* x dn*/dt is
        the set-point's (zero for a still set-point, so only the swing is damped, not a
        commanded turn). Along the attachment point's yaw velocity: at the bar-yaw frequency
        the vehicle responds as a free mass, moves against that velocity, and its cable's
        tension brakes the bar (docs/control.md). Zero for k_psi = 0."""
        n0, n1, _ = _floats(x.n)
        w = float(x.omega[2])
        if rate is not None:
            s0, s1, _ = _floats(sp.n)
            r0, r1, _ = _floats(rate.n_dot)
            w -= (s0 * r1 - s1 * r0) / math.sqrt(s0 * s0 + s1 * s1)  # e3^T (n* x dn*/dt)
        k, sdy = self.gains.k_psi, self._sd_f[1]
        out = []
        for d, m in zip(self._d_f, self._m_f, strict=True):
            push = k * m * _sat(d * w, sdy)
            out.append((-push * n1, push * n0, 0.0))  # e3 x n = (-n1, n0, 0)
        return out
