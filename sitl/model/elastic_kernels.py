"""The elastic-cable plant's equations as kernels (T (1)-(2), P&D (36), ground contact).

The only code of the plant's vector field: sitl/model/elastic.py's `derivative`, `step`,
`cable_forces` and `attachment_points` are wrappers over these, and the elastic world
(sitl/world/elastic_world.py) steps with `step_flat`. The equations are those of
sitl/model/elastic.py's module docstring, with the corrections of docs/errata.md.

Flat layouts (sitl/model/elastic.py packs them):

- state x (36,): p_L, v_L, R_L (row-major), ω_L, p_R1, p_R2, v_R1, v_R2, r_1, r_2;
- inputs u (20,): T_1, T_2, r_d1, r_d2, load force (world), load torque (load frame), and
  the double-integrator robots' accelerations u_R1, u_R2;
- constants c (32,) (`elastic.plant_constants`), unpacked by name in `_load_constants`,
  `_cable_constants` and `_ground_constants` (their order is the packing order).

R_L is projected back onto SO(3) outside the kernels (numpy's SVD, `elastic.project_rotation`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from sitl.kernels import compiled
from sitl.model.rk4 import rk4_step

__all__ = [
    "N_CONSTANTS",
    "N_INPUTS",
    "N_STATE",
    "BatchKernels",
    "batch_cables",
    "batch_kernels",
    "cable_forces_flat",
    "compiled_cable_forces",
    "compiled_derivative",
    "compiled_step",
    "derivative_flat",
    "derivatives_flat",
    "normalise_rows",
    "step_flat",
    "steps_flat",
]

N_STATE = 36
"""Floats in a flat state."""
N_INPUTS = 20
"""Floats in flat inputs."""
N_CONSTANTS = 32
"""Floats in the plant's constants."""


def _load_constants(c: np.ndarray) -> tuple[float, ...]:
    """(g, m_L, J_L (3), B_L (3), 1.0 for double-integrator robots else 0.0)."""
    return c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[31]


def _cable_constants(c: np.ndarray, k: int) -> tuple[float, ...]:
    """Cable / robot k: (^L b_k (3), k_k, l0_k, c_k, m_Rk, d_R, k_θ)."""
    return (
        c[8 + 3 * k], c[9 + 3 * k], c[10 + 3 * k], c[14 + k], c[16 + k], c[18 + k], c[20 + k],
        c[22], c[23],
    )  # fmt: skip


def _ground_constants(c: np.ndarray) -> tuple[float, ...]:
    """(1.0 if the floor is on else 0.0, k_g, c_g, μ, ε², vehicle rest height, load rest
    height)."""
    return c[24], c[25], c[26], c[27], c[28], c[29], c[30]


def _contact(
    height: float, vx: float, vy: float, vz: float, rest: float, c: np.ndarray
) -> tuple[float, float, float]:
    """Penalty normal force F_n = max(0, k_g δ - c_g δ') (δ = rest - height, zero above rest)
    and regularised Coulomb friction F_t = -μ F_n v_t / sqrt(|v_t|² + ε²) at a point of
    velocity (vx, vy, vz): (F_t x, F_t y, F_n), N."""
    _, k_g, c_g, mu, eps2, _, _ = _ground_constants(c)
    depth = rest - height
    fn = k_g * depth - c_g * vz
    fn = fn if (fn >= 0.0 or fn != fn) else 0.0
    fn = fn if depth > 0.0 else 0.0
    speed = math.sqrt((vx * vx + vy * vy) + eps2)
    s = -(mu * fn / speed)
    return s * vx, s * vy, fn


def _attachment(x: np.ndarray, c: np.ndarray, k: int) -> tuple[float, ...]:
    """b_k = p_L + R_L ^L b_k and b_k' = v_L + R_L (ω_L × ^L b_k), world (T Section II)."""
    R = x[6:15]
    w0, w1, w2 = x[15], x[16], x[17]
    l0, l1, l2, _, _, _, _, _, _ = _cable_constants(c, k)
    b0 = x[0] + (R[0] * l0 + R[1] * l1 + R[2] * l2)
    b1 = x[1] + (R[3] * l0 + R[4] * l1 + R[5] * l2)
    b2 = x[2] + (R[6] * l0 + R[7] * l1 + R[8] * l2)
    c0, c1, c2 = w1 * l2 - w2 * l1, w2 * l0 - w0 * l2, w0 * l1 - w1 * l0
    bd0 = x[3] + (R[0] * c0 + R[1] * c1 + R[2] * c2)
    bd1 = x[4] + (R[3] * c0 + R[4] * c1 + R[5] * c2)
    bd2 = x[5] + (R[6] * c0 + R[7] * c1 + R[8] * c2)
    return b0, b1, b2, bd0, bd1, bd2


def _cable(x: np.ndarray, c: np.ndarray, k: int) -> tuple[float, ...]:
    """Cable k of (1): f_k = t n_k, t = k_k (|l_k| - l0_k) + c_k d|l_k|/dt while taut (never
    negative), l_k = p_Rk - b_k: (f_k (3), b_k (3), b_k' (3))."""
    _, _, _, stiffness, rest, damping, _, _, _ = _cable_constants(c, k)
    b0, b1, b2, bd0, bd1, bd2 = _attachment(x, c, k)
    e0, e1, e2 = x[18 + 3 * k] - b0, x[19 + 3 * k] - b1, x[20 + 3 * k] - b2
    length = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    den = 1e-12 if length < 1e-12 else length
    n0, n1, n2 = e0 / den, e1 / den, e2 / den
    stretch = length - rest
    q0, q1, q2 = x[24 + 3 * k] - bd0, x[25 + 3 * k] - bd1, x[26 + 3 * k] - bd2
    rate = n0 * q0 + n1 * q1 + n2 * q2
    t = stiffness * stretch + damping * rate
    t = (t if (t >= 0.0 or t != t) else 0.0) if stretch > 0.0 else 0.0
    return t * n0, t * n1, t * n2, b0, b1, b2, bd0, bd1, bd2


def _robot(
    d: np.ndarray, x: np.ndarray, u: np.ndarray, c: np.ndarray, k: int, f: tuple[float, ...]
) -> None:
    """Robot k's rows of the derivative d (p_Rk', v_Rk', r_k'), f its cable's force on the
    load. Double integrator (2): v_R' = u_R, r carried unchanged. Attitude loop:
    m_R v_R' = T r - f - d_R v_R - m_R g e3 (+ contact), and P&D (36),
    r' = k_θ (r × r_d) × r with r_d normalised (a zero r_d holds r)."""
    g, _, _, _, _, _, _, _, di = _load_constants(c)
    _, _, _, _, _, _, m, drag, gain = _cable_constants(c, k)
    v0, v1, v2 = x[24 + 3 * k], x[25 + 3 * k], x[26 + 3 * k]
    d[18 + 3 * k], d[19 + 3 * k], d[20 + 3 * k] = v0, v1, v2
    if di != 0.0:
        for j in range(3):
            d[24 + 3 * k + j] = u[14 + 3 * k + j]
            d[30 + 3 * k + j] = 0.0
        return
    r0, r1, r2 = x[30 + 3 * k], x[31 + 3 * k], x[32 + 3 * k]
    T = u[k]
    h0 = (T * r0 - f[0]) - drag * v0
    h1 = (T * r1 - f[1]) - drag * v1
    h2 = (T * r2 - f[2]) - drag * v2
    ground, _, _, _, _, rest_vehicle, _ = _ground_constants(c)
    if ground != 0.0:
        g0, g1, g2 = _contact(x[20 + 3 * k], v0, v1, v2, rest_vehicle, c)
        h0, h1, h2 = h0 + g0, h1 + g1, h2 + g2
    d[24 + 3 * k], d[25 + 3 * k], d[26 + 3 * k] = h0 / m, h1 / m, h2 / m - g
    a0, a1, a2 = u[2 + 3 * k], u[3 + 3 * k], u[4 + 3 * k]
    nrd = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if nrd > 1e-9:
        a0, a1, a2 = a0 / nrd, a1 / nrd, a2 / nrd
    else:
        a0, a1, a2 = r0, r1, r2
    s0, s1, s2 = r1 * a2 - r2 * a1, r2 * a0 - r0 * a2, r0 * a1 - r1 * a0
    d[30 + 3 * k] = gain * (s1 * r2 - s2 * r1)
    d[31 + 3 * k] = gain * (s2 * r0 - s0 * r2)
    d[32 + 3 * k] = gain * (s0 * r1 - s1 * r0)


def derivative_flat(x: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The plant's vector field on flat arrays -> a new (36,) array: p_L', v_L', R_L' =
    R_L S(ω_L), ω_L', p_R', v_R', r'. The load: m_L p_L'' = -m_L g e3 + Σ F_i + load force,
    J_L ω_L' = Σ ^L b_i × R_Lᵀ F_i + torque - ω_L × J_L ω_L - B_L ω_L, with F_i = f_i plus
    the floor's contact at B_i."""
    g, m_L, J0, J1, J2, B0, B1, B2, _ = _load_constants(c)
    ground, _, _, _, _, _, rest_load = _ground_constants(c)
    R = x[6:15]
    w0, w1, w2 = x[15], x[16], x[17]
    d = np.empty(36)
    F = np.empty(6)  # forces at B_i, world
    for k in range(2):
        f = _cable(x, c, k)
        F[3 * k], F[3 * k + 1], F[3 * k + 2] = f[0], f[1], f[2]
        if ground != 0.0:
            g0, g1, g2 = _contact(f[5], f[6], f[7], f[8], rest_load, c)
            F[3 * k], F[3 * k + 1], F[3 * k + 2] = f[0] + g0, f[1] + g1, f[2] + g2
        _robot(d, x, u, c, k, f)
    d[0], d[1], d[2] = x[3], x[4], x[5]
    d[3] = ((F[0] + F[3]) + u[8]) / m_L
    d[4] = ((F[1] + F[4]) + u[9]) / m_L
    d[5] = -g + ((F[2] + F[5]) + u[10]) / m_L
    tq0, tq1, tq2 = u[11], u[12], u[13]
    for k in range(2):
        l0, l1, l2, _, _, _, _, _, _ = _cable_constants(c, k)
        F0, F1, F2 = F[3 * k], F[3 * k + 1], F[3 * k + 2]
        o0 = R[0] * F0 + R[3] * F1 + R[6] * F2  # R_Lᵀ F_k
        o1 = R[1] * F0 + R[4] * F1 + R[7] * F2
        o2 = R[2] * F0 + R[5] * F1 + R[8] * F2
        tq0, tq1, tq2 = (
            tq0 + (l1 * o2 - l2 * o1),
            tq1 + (l2 * o0 - l0 * o2),
            tq2 + (l0 * o1 - l1 * o0),
        )
    j0, j1, j2 = J0 * w0, J1 * w1, J2 * w2
    d[15] = ((tq0 - (w1 * j2 - w2 * j1)) - B0 * w0) / J0
    d[16] = ((tq1 - (w2 * j0 - w0 * j2)) - B1 * w1) / J1
    d[17] = ((tq2 - (w0 * j1 - w1 * j0)) - B2 * w2) / J2
    for i in range(3):  # R_L S(ω_L)
        a0, a1, a2 = R[3 * i], R[3 * i + 1], R[3 * i + 2]
        d[6 + 3 * i] = a1 * w2 - a2 * w1
        d[7 + 3 * i] = a2 * w0 - a0 * w2
        d[8 + 3 * i] = a0 * w1 - a1 * w0
    return d


def _normalise_dirs(x: np.ndarray) -> None:
    """r_1, r_2 of a flat state made unit, in place."""
    for k in range(2):
        r0, r1, r2 = x[30 + 3 * k], x[31 + 3 * k], x[32 + 3 * k]
        nr = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        x[30 + 3 * k], x[31 + 3 * k], x[32 + 3 * k] = r0 / nr, r1 / nr, r2 / nr


def step_flat(
    x: np.ndarray, u0: np.ndarray, u_half: np.ndarray, u1: np.ndarray, h: float, c: np.ndarray
) -> np.ndarray:
    """One RK4 step (sitl/model/rk4.py) of length h (s), inputs u0, u_half, u1 at the step's
    start, middle and end, then r_i renormalised; R_L NOT yet projected onto SO(3)
    (`elastic.project_rotation`): a new (36,) array."""
    y = rk4_step(x, u0, u_half, u1, h, c)
    _normalise_dirs(y)
    return y


def cable_forces_flat(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """f_1, f_2 of (1) of a flat state, (6,) N, world: the cables' forces on the load."""
    out = np.empty(6)
    for k in range(2):
        f = _cable(x, c, k)
        out[3 * k], out[3 * k + 1], out[3 * k + 2] = f[0], f[1], f[2]
    return out


def derivatives_flat(X: np.ndarray, U: np.ndarray, c: np.ndarray) -> np.ndarray:
    """`derivative_flat` of every row of a batch: X (B, 36), U (B, 20) -> (B, 36)."""
    out = np.empty_like(X)
    for b in range(X.shape[0]):
        out[b] = derivative_flat(X[b], U[b], c)
    return out


def steps_flat(X: np.ndarray, U: np.ndarray, h: float, c: np.ndarray) -> np.ndarray:
    """`step_flat` of every row of a batch, inputs held over the step -> (B, 36)."""
    out = np.empty_like(X)
    for b in range(X.shape[0]):
        out[b] = step_flat(X[b], U[b], U[b], U[b], h, c)
    return out


def batch_cables(X: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Every row's cable forces f_1, f_2 (`cable_forces_flat`) and attachment points b_1,
    b_2, world: (B, 12)."""
    out = np.empty((X.shape[0], 12))
    for b in range(X.shape[0]):
        for k in range(2):
            f = _cable(X[b], c, k)
            for j in range(3):
                out[b, 3 * k + j] = f[j]
                out[b, 6 + 3 * k + j] = f[3 + j]
    return out


def normalise_rows(X: np.ndarray) -> None:
    """r_1, r_2 of every row of a batch made unit, in place."""
    for b in range(X.shape[0]):
        _normalise_dirs(X[b])


@functools.cache
def _compiled_cable() -> Callable[..., tuple[float, ...]]:
    attachment = compiled(_attachment, _cable_constants=compiled(_cable_constants))
    return compiled(_cable, _cable_constants=compiled(_cable_constants), _attachment=attachment)


@functools.cache
def compiled_derivative() -> Callable[..., np.ndarray]:
    loads, grounds = compiled(_load_constants), compiled(_ground_constants)
    cables = compiled(_cable_constants)
    contact = compiled(_contact, _ground_constants=grounds)
    robot = compiled(
        _robot,
        _load_constants=loads,
        _cable_constants=cables,
        _ground_constants=grounds,
        _contact=contact,
    )
    return compiled(
        derivative_flat,
        _load_constants=loads,
        _cable_constants=cables,
        _ground_constants=grounds,
        _contact=contact,
        _cable=_compiled_cable(),
        _robot=robot,
    )


@functools.cache
def compiled_step() -> Callable[..., np.ndarray]:
    """The compiled `step_flat` (x (36,), u0, u_half, u1 (20,), h s, c) -> (36,)."""
    return compiled(
        step_flat,
        rk4_step=compiled(rk4_step, derivative=compiled_derivative()),
        _normalise_dirs=compiled(_normalise_dirs),
    )


@functools.cache
def compiled_cable_forces() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The compiled `cable_forces_flat` (x (36,), c) -> (6,)."""
    return compiled(cable_forces_flat, _cable=_compiled_cable())


class BatchKernels(NamedTuple):
    """The batch kernels of sitl/model/elastic.py's structured API, compiled: derivatives
    (`derivatives_flat`), steps (`steps_flat`), cables (`batch_cables`), normalise
    (`normalise_rows`)."""

    derivatives: Callable[..., np.ndarray]
    steps: Callable[..., np.ndarray]
    cables: Callable[..., np.ndarray]
    normalise: Callable[[np.ndarray], None]


@functools.cache
def batch_kernels() -> BatchKernels:
    """The compiled `BatchKernels` (built on first use)."""
    return BatchKernels(
        compiled(derivatives_flat, derivative_flat=compiled_derivative()),
        compiled(steps_flat, step_flat=compiled_step()),
        compiled(batch_cables, _cable=_compiled_cable()),
        compiled(normalise_rows, _normalise_dirs=compiled(_normalise_dirs)),
    )
