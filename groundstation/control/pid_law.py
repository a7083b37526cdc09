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

`PidLaw.step` computes with `pid_kernel`, plain-float Python compiled by numba (the same
numbers as the plain Python, bit for bit).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.control.setpoints import SetpointRate
from groundstation.signals import ControlOutput, Setpoint, SystemState, direct_init
from sitl.model.compiled import compiled, freeze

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
    "pid_kernel",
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
        bound = 0.0 if integrand_bound is None else integrand_bound
        scalars = (model.gravity, gains.ki_z, saturation.i_z, gains.k_psi)
        # `pid_kernel`'s constants, in the _M ... _XI_MAX layout
        self._consts = np.concatenate((
            self._m, self._mz, self._d, self._l, self._kp, self._kd, self._sp, self._sd,
            np.array([*scalars, integrand_bound is not None, bound, self.xi_max], dtype=float),
        ))  # fmt: skip
        if self._consts.shape != (_N_CONSTS,):
            raise ValueError("kp, kd and the p, d saturations need 3 entries each")
        self._kernel = compiled_pid_kernel()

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
        are, into one (4, 2, 3) array whose views are the outputs. Numba, not Python: a step
        costs 3.4 us, `pid_kernel` as plain Python 13 us on its own and the former plain-float
        step 10.8 us (tests/benchmarks/bench_law.py). The arrays are float64, shaped as
        `SystemState` and `Setpoint` say."""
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
        try:
            self._kernel(*args)
        except TypeError:  # arrays of another kind than the kernel's (`freeze`): same numbers
            pid_kernel(*args)
        return PidState(xi=out[3, 1, :2]), ControlOutput(x.t, out[0], out[3, 0, :2], out[1], out[2])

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
        moving = rate is not None
        n_dot = rate.n_dot if rate is not None else _NO_RATE
        w = _yaw_rate_error(float(x.omega[2]), _floats(sp.n), _floats(n_dot), moving)
        out = []
        for i in (0, 1):
            push = _yaw_push(self._consts.tolist(), i, w)
            out.append((-push * n1, push * n0, 0.0))  # e3 x n = (-n1, n0, 0)
        return out


# PidLaw._consts: the law's constants, packed once (indices; (2,) per vehicle, (3,) per axis)
_M, _MZ, _D, _L = 0, 2, 4, 6  # m_i, m_i + s_i m^, d_i, l_i
_KP, _KD, _SP, _SD = 8, 11, 14, 17  # k_p, k_d, sigma_p, sigma_d of (10)
_G, _KI, _IZ, _KPSI, _BOUNDED, _BOUND, _XI_MAX, _N_CONSTS = 20, 21, 22, 23, 24, 25, 26, 27
_Floats = Sequence[float] | np.ndarray
_NO_RATE = np.zeros(3)  # v and n_dot of a still set-point (never written)


def _yaw_rate_error(w: float, sp_n: _Floats, n_dot: _Floats, moving: bool) -> float:
    """e3^T (omega - omega*) of `PidLaw.yaw_damping`: w = e3^T omega, omega* = n* x dn*/dt
    (e3^T of it over |n*|; none for a still set-point)."""
    if moving:
        s0, s1, r0, r1 = sp_n[0], sp_n[1], n_dot[0], n_dot[1]
        w -= (s0 * r1 - s1 * r0) / math.sqrt(s0 * s0 + s1 * s1)  # e3^T (n* x dn*/dt)
    return w


def _yaw_push(c: _Floats, i: int, w: float) -> float:
    """k_psi m_i sigma(d_i w, sigma_dy): vehicle i's push along e3 x n (`yaw_damping`)."""
    return c[_KPSI] * c[_M + i] * _sat(c[_D + i] * w, c[_SD + 1])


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
    """`PidLaw.step`'s numbers into out (4, 2, 3): [0] force u_i of (43) (plus
    `yaw_damping` when k_psi != 0), [1] p_i - p_i*, [2] v_i - v_i*, [3, 0, :2] the xi used,
    [3, 1, :2] the next xi (the same xi when not integrating). Plain float arithmetic on
    3-vectors, the operations of vehicle_setpoints, setpoint_frame and the products R^T e,
    R u^pd in a fixed order (the reference numbers). c: `PidLaw._consts`; v, n_dot: the
    set-point's rate when `moving`; `integrate`: the caller's flag and x.valid."""
    n0, n1 = sp_n[0], sp_n[1]
    nn = math.sqrt(n0 * n0 + n1 * n1)
    nx, ny = n0 / nn, n1 / nn  # R = [n, e3 x n, e3], e3 x n = (-ny, nx, 0)
    px, py, pz = sp_p[0], sp_p[1], sp_p[2]
    kpx, kpy, kpz = c[_KP], c[_KP + 1], c[_KP + 2]
    kdx, kdy, kdz = c[_KD], c[_KD + 1], c[_KD + 2]
    spx, spy, spz = c[_SP], c[_SP + 1], c[_SP + 2]
    sdx, sdy, sdz = c[_SD], c[_SD + 1], c[_SD + 2]
    g, ki, iz = c[_G], c[_KI], c[_IZ]
    damped = c[_KPSI] != 0.0
    w = _yaw_rate_error(omega[2], sp_n, n_dot, moving) if damped else 0.0
    finite = True
    for i in range(2):
        d, l_i, m, mz = c[_D + i], c[_L + i], c[_M + i], c[_MZ + i]
        ex = p_uav[i, 0] - (px + d * nx)
        ey = p_uav[i, 1] - (py + d * ny)
        ez = p_uav[i, 2] - (pz + l_i)
        if moving:
            fx = v_uav[i, 0] - (v[0] + d * n_dot[0])
            fy = v_uav[i, 1] - (v[1] + d * n_dot[1])
            fz = v_uav[i, 2] - (v[2] + d * n_dot[2])
        else:
            fx, fy, fz = v_uav[i, 0], v_uav[i, 1], v_uav[i, 2]
        # R^T (p_i - p_i*) and R^T (v_i - v_i*), then u_i^pd of (10) in the set-point frame
        ea, eb = ex * nx + ey * ny, ey * nx - ex * ny
        fa, fb = fx * nx + fy * ny, fy * nx - fx * ny
        a = -m * (kpx * _sat(ea, spx) + kdx * _sat(fa, sdx))
        b = -m * (kpy * _sat(eb, spy) + kdy * _sat(fb, sdy))
        cz = -mz * (kpz * _sat(ez, spz) + kdz * _sat(fz, sdz))
        xi_i = xi[i]
        lift = mz * _sat(ki * xi_i, iz)
        u0, u1, u2 = a * nx - b * ny, a * ny + b * nx, (mz * g + cz) + lift  # R u^pd + ...
        if damped:  # beyond P&D: damp the bar's yaw swing (docs/control.md)
            push = _yaw_push(c, i, w)
            u0, u1, u2 = u0 + -push * n[1], u1 + push * n[0], u2 + 0.0  # e3 x n
        out[0, i, 0], out[0, i, 1], out[0, i, 2] = u0, u1, u2
        out[1, i, 0], out[1, i, 1], out[1, i, 2] = ex, ey, ez
        out[2, i, 0], out[2, i, 1], out[2, i, 2] = fx, fy, fz
        r = -ez if c[_BOUNDED] == 0.0 else _sat(-ez, c[_BOUND])
        finite = finite and math.isfinite(r)
        out[3, 0, i] = xi_i
        out[3, 1, i] = dt * r  # the increment, for now
    lim = c[_XI_MAX]
    for i in range(2):
        if integrate and finite:
            z = out[3, 0, i] + out[3, 1, i]
            z = -lim if -lim > z else z  # = max(z, -lim)
            out[3, 1, i] = lim if lim < z else z  # = min(z, lim)
        else:
            out[3, 1, i] = out[3, 0, i]
    out[3, 0, 2] = out[3, 1, 2] = 0.0


@functools.cache
def compiled_pid_kernel() -> Callable[..., Any]:
    """`pid_kernel` compiled by numba (cached on disk across runs) and called once on the
    loop's argument types, so a process compiles or loads it when it builds its first
    `PidLaw`, not at its first tick (a fresh machine's first compile takes seconds)."""
    sat_c = compiled(_sat)
    kernel = compiled(
        pid_kernel,
        _sat=sat_c,
        _yaw_rate_error=compiled(_yaw_rate_error),
        _yaw_push=compiled(_yaw_push, _sat=sat_c),
    )
    v3, v23 = np.ones(3), np.ones((2, 3))
    return freeze(kernel, np.empty((4, 2, 3)), np.ones(_N_CONSTS), np.ones(2), v23, v23, v3, v3,
                  v3, v3, v3, v3, 0.01, True, True)  # fmt: skip
