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

`pid_kernel` is the law's only code (a kernel, sitl/kernels.py): `PidLaw.step` calls it
compiled, `PidLaw.vehicle_setpoints` shares its set-point arithmetic.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.control.setpoints import SetpointRate
from groundstation.signals import ControlOutput, Setpoint, SystemState, direct_init
from sitl.kernels import compiled, freeze

__all__ = [
    "EXPERIMENT_GAINS",
    "EXPERIMENT_SATURATION",
    "LawModel",
    "PidGains",
    "PidLaw",
    "PidSaturation",
    "PidState",
    "bar_shares",
    "compiled_pid_kernel",
    "compiled_setpoints_kernel",
    "pid_kernel",
    "sat",
    "sat_inv",
    "sat_slope",
    "setpoint_frame",
    "setpoints_kernel",
]

E3 = np.array([0.0, 0.0, 1.0])


def sat(x: Any, bound: Any) -> Any:
    """sigma(x, b) = b x / sqrt(b^2 + x^2), in (-b, b) (Notation); floats (also compiled, in
    `pid_kernel`) or arrays."""
    return bound * x / np.sqrt(bound * bound + x * x)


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


@direct_init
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
        # |xi| <= xi_max  <=>  |sigma(k_iz xi)| <= windup_fraction sigma_iz
        if gains.ki_z > 0.0:
            self.xi_max = float(sat_inv(windup_fraction * saturation.i_z, saturation.i_z)) / (
                gains.ki_z
            )
        else:
            self.xi_max = 0.0
        if not len(gains.kp) == len(gains.kd) == len(saturation.p) == len(saturation.d) == 3:
            raise ValueError("kp, kd and the p, d saturations need 3 entries each")
        bound = 0.0 if integrand_bound is None else integrand_bound
        self._consts = np.array(  # `pid_kernel`'s constants, in the order it unpacks them
            [
                *(self._m[0], self._mz[0], self._d[0], self._l[0]),
                *(self._m[1], self._mz[1], self._d[1], self._l[1]),
                *self._kp, *self._kd, *self._sp, *self._sd,
                model.gravity, gains.ki_z, saturation.i_z, gains.k_psi,
                float(integrand_bound is not None), bound, self.xi_max,
            ],
            dtype=float,
        )  # fmt: skip
        self._kernel = compiled_pid_kernel()
        self._setpoints = compiled_setpoints_kernel()

    # -- set-points ---------------------------------------------------------------------
    def vehicle_setpoints(self, sp: Setpoint) -> np.ndarray:
        """(2, 3) p_i* = p* + d_i n* + l_i e3 (Remark 1 applied to (8)), as `pid_kernel`."""
        out = np.empty((2, 3))
        self._setpoints(out, self._consts, sp.p, sp.n)
        return out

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
        if rate is None:
            return self.step_rates(state, x, sp, dt, integrate, None, None)
        return self.step_rates(state, x, sp, dt, integrate, rate.v, rate.n_dot)

    def step_rates(
        self,
        state: PidState,
        x: SystemState,
        sp: Setpoint,
        dt: float,
        integrate: bool,
        v: np.ndarray | None,
        n_dot: np.ndarray | None,
    ) -> tuple[PidState, ControlOutput]:
        """`step` with the set-point's rate as its two arrays v = dp*/dt, n_dot = dn*/dt
        (both None: a still set-point), so a caller holding them needs no `SetpointRate`.

        The numbers are `pid_kernel`'s, compiled by numba: one call on the arrays as they
        are, into one (4, 2, 3) array whose views are the outputs (3.4 us a step; as plain
        Python 13 us, tests/benchmarks/bench_law.py). The arrays are shaped as `SystemState`
        and `Setpoint` say (another kind: `sitl.kernels.FrozenKernel`'s rule)."""
        if dt < 0.0:
            raise ValueError("dt must be >= 0")
        moving = v is not None
        if not moving:
            v = n_dot = _NO_RATE
        out = np.empty((4, 2, 3))
        ok = integrate and x.valid
        args: tuple[Any, ...] = (
            out, self._consts, state.xi, x.p_uav, x.v_uav, sp.p, sp.n, v, n_dot, x.n, x.omega,
            dt, moving, ok,
        )  # fmt: skip
        self._kernel(*args)
        return PidState(xi=out[3, 1, :2]), ControlOutput(x.t, out[0], out[3, 0, :2], out[1], out[2])


_NO_RATE = np.zeros(3)  # v and n_dot of a still set-point (never written)


def _setpoint_axis(sp_n: np.ndarray) -> tuple[float, float]:
    """n* horizontal and normalised: R = [n*, e3 x n*, e3] of Remark 1, e3 x n* = (-ny, nx, 0)."""
    n0, n1 = sp_n[0], sp_n[1]
    nn = math.sqrt(n0 * n0 + n1 * n1)
    return n0 / nn, n1 / nn


def _vehicle_setpoint(
    sp_p: np.ndarray, nx: float, ny: float, d: float, l_i: float
) -> tuple[float, float, float]:
    """p_i* = p* + d_i n* + l_i e3 (Remark 1, (8))."""
    return sp_p[0] + d * nx, sp_p[1] + d * ny, sp_p[2] + l_i


def setpoints_kernel(out: np.ndarray, c: np.ndarray, sp_p: np.ndarray, sp_n: np.ndarray) -> None:
    """`PidLaw.vehicle_setpoints` into out (2, 3); c: `PidLaw._consts`."""
    nx, ny = _setpoint_axis(sp_n)
    for i in range(2):
        _, _, d, l_i = c[4 * i : 4 * i + 4]
        out[i, 0], out[i, 1], out[i, 2] = _vehicle_setpoint(sp_p, nx, ny, d, l_i)


def _yaw_rate_error(w: float, sp_n: np.ndarray, n_dot: np.ndarray, moving: bool) -> float:
    """e3^T (omega - omega*) of the yaw damping: w = e3^T omega, omega* = n* x dn*/dt
    (e3^T of it over |n*|; none for a still set-point)."""
    if moving:
        s0, s1, r0, r1 = sp_n[0], sp_n[1], n_dot[0], n_dot[1]
        w -= (s0 * r1 - s1 * r0) / math.sqrt(s0 * s0 + s1 * s1)  # e3^T (n* x dn*/dt)
    return w


def pid_kernel(
    out: np.ndarray,
    c: np.ndarray,
    xi: np.ndarray,
    p_uav: np.ndarray,
    v_uav: np.ndarray,
    sp_p: np.ndarray,
    sp_n: np.ndarray,
    v: np.ndarray,
    n_dot: np.ndarray,
    n: np.ndarray,
    omega: np.ndarray,
    dt: float,
    moving: bool,
    integrate: bool,
) -> None:
    """`PidLaw.step`'s numbers into out (4, 2, 3): [0] force u_i of (43) (plus the yaw
    damping when k_psi != 0), [1] p_i - p_i*, [2] v_i - v_i*, [3, 0, :2] the xi used,
    [3, 1, :2] the next xi (the same xi when not integrating). c: `PidLaw._consts`; v, n_dot:
    the set-point's rate when `moving`; `integrate`: the caller's flag and x.valid.

    Beyond P&D, the yaw damping (docs/control.md) adds to u_i

        u_i^psi = k_psi m_i sigma(d_i e3^T (omega - omega*), sigma_dy) (e3 x n),

    saturated like the y row of (10): d_i e3^T omega is the tangential speed (m/s) of the
    bar's attachment point i, with omega and n the estimator's; omega* = n* x dn*/dt is the
    set-point's (zero for a still set-point, so only the swing is damped, not a commanded
    turn). At the bar-yaw frequency the vehicle responds as a free mass, moves against that
    velocity, and its cable's tension brakes the bar. Zero for k_psi = 0."""
    kpx, kpy, kpz, kdx, kdy, kdz, spx, spy, spz, sdx, sdy, sdz = c[8:20]
    g, ki, iz, kpsi, bounded, bound, lim = c[20:27]
    nx, ny = _setpoint_axis(sp_n)
    damped = kpsi != 0.0
    w = _yaw_rate_error(omega[2], sp_n, n_dot, moving) if damped else 0.0
    finite = True
    for i in range(2):
        m, mz, d, l_i = c[4 * i : 4 * i + 4]
        s0, s1, s2 = _vehicle_setpoint(sp_p, nx, ny, d, l_i)
        ex, ey, ez = p_uav[i, 0] - s0, p_uav[i, 1] - s1, p_uav[i, 2] - s2
        if moving:  # v_i* = v* + d_i dn*/dt
            fx = v_uav[i, 0] - (v[0] + d * n_dot[0])
            fy = v_uav[i, 1] - (v[1] + d * n_dot[1])
            fz = v_uav[i, 2] - (v[2] + d * n_dot[2])
        else:
            fx, fy, fz = v_uav[i, 0], v_uav[i, 1], v_uav[i, 2]
        # R^T (p_i - p_i*) and R^T (v_i - v_i*), then u_i^pd of (10) in the set-point frame
        ea, eb = ex * nx + ey * ny, ey * nx - ex * ny
        fa, fb = fx * nx + fy * ny, fy * nx - fx * ny
        a = -m * (kpx * sat(ea, spx) + kdx * sat(fa, sdx))
        b = -m * (kpy * sat(eb, spy) + kdy * sat(fb, sdy))
        cz = -mz * (kpz * sat(ez, spz) + kdz * sat(fz, sdz))
        xi_i = xi[i]
        lift = mz * sat(ki * xi_i, iz)
        u0, u1, u2 = a * nx - b * ny, a * ny + b * nx, (mz * g + cz) + lift  # R u^pd + ...
        if damped:  # beyond P&D: damp the bar's yaw swing, along e3 x n
            push = kpsi * m * sat(d * w, sdy)
            u0, u1, u2 = u0 + -push * n[1], u1 + push * n[0], u2 + 0.0
        out[0, i, 0], out[0, i, 1], out[0, i, 2] = u0, u1, u2
        out[1, i, 0], out[1, i, 1], out[1, i, 2] = ex, ey, ez
        out[2, i, 0], out[2, i, 1], out[2, i, 2] = fx, fy, fz
        r = -ez if bounded == 0.0 else sat(-ez, bound)
        finite = finite and math.isfinite(r)
        out[3, 0, i] = xi_i
        out[3, 1, i] = dt * r  # the increment, for now
    for i in range(2):
        if integrate and finite:
            z = out[3, 0, i] + out[3, 1, i]
            z = -lim if -lim > z else z  # = max(z, -lim)
            out[3, 1, i] = lim if lim < z else z  # = min(z, lim)
        else:
            out[3, 1, i] = out[3, 0, i]
    out[3, 0, 2] = out[3, 1, 2] = 0.0


_N_CONSTS = 27


@functools.cache
def compiled_pid_kernel() -> Callable[..., Any]:
    """`pid_kernel` compiled by numba (cached on disk across runs) and frozen on the loop's
    argument types (`sitl.kernels.freeze`): a process compiles or loads it when it builds
    its first `PidLaw` (or warms the flight's kernels), never at a tick."""
    axis = compiled(_setpoint_axis)
    kernel = compiled(
        pid_kernel,
        sat=compiled(sat),
        _setpoint_axis=axis,
        _vehicle_setpoint=compiled(_vehicle_setpoint),
        _yaw_rate_error=compiled(_yaw_rate_error),
    )
    v3, v23 = np.ones(3), np.ones((2, 3))
    return freeze(kernel, np.empty((4, 2, 3)), np.ones(_N_CONSTS), np.ones(2), v23, v23, v3, v3,
                  v3, v3, v3, v3, 0.01, True, True)  # fmt: skip


@functools.cache
def compiled_setpoints_kernel() -> Callable[..., Any]:
    """`setpoints_kernel` compiled and frozen (`compiled_pid_kernel`'s set-point code)."""
    kernel = compiled(
        setpoints_kernel,
        _setpoint_axis=compiled(_setpoint_axis),
        _vehicle_setpoint=compiled(_vehicle_setpoint),
    )
    return freeze(kernel, np.empty((2, 3)), np.ones(_N_CONSTS), np.ones(3), np.ones(3))
