"""Rigid-cable model of two point-mass vehicles carrying a bar (P&D (1)-(9)), general form.

Unequal vehicle masses m_i, cable lengths l_i and signed attachment offsets d_i along the bar
axis n from its centre of mass. World frame z up (e3), SI units. The paper's formulas are used
with the corrections of docs/errata.md: the bar's angular row of (6) is
J ω' = d1 T1 S(n) n1 + d2 T2 S(n) n2, and (7) reads M_T T = b with

    M_T = diag(m/m1, m/m2) + [[1, c], [c, 1]] + (m/J) [[d1² |a|², d1 d2 aᵀb], [d1 d2 aᵀb, d2² |b|²]]
    b_i = (m/m_i) n_iᵀ u_i + m |v_i − (v + d_i S(ω) n)|² / l_i + m d_i |ω|² nᵀ n_i

with c = n1ᵀ n2, a = S(n) n1, b = S(n) n2 (gravity cancels).

The equations are kernels (sitl/kernels.py) on a flat state of 24 floats (hand-written float
arithmetic, the 2x2 solve of (7) in closed form), in the order of (2),
``(p, v, n, ω, p1, p2, v1, v2)`` -- see `to_flat` / `from_flat`: `derivative_flat` (6),
`tensions_flat` (7), `project_flat` (the projection onto (1)) and `step_flat` (one RK4 step,
sitl/model/rk4.py, then the projection), each compiled by its ``compiled_*`` builder. The
`RigidState` functions (`derivative`, `cable_tensions`, `project`) are thin wrappers over the
compiled kernels for tests and callers who prefer arrays.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sitl.kernels import compiled
from sitl.model.rk4 import rk4_step

__all__ = [
    "RigidParams",
    "RigidState",
    "cable_directions",
    "cable_tensions",
    "compiled_derivative",
    "compiled_project",
    "compiled_step",
    "compiled_tensions",
    "derivative",
    "derivative_flat",
    "equilibrium",
    "from_flat",
    "plant_constants",
    "project",
    "project_flat",
    "step_flat",
    "tensions_flat",
    "to_flat",
]


@dataclass(frozen=True)
class RigidParams:
    """Physical parameters of the quadrotors-bar system (P&D Section III).

    gravity: m/s².  bar_mass: m, kg.  bar_inertia: J, kg m², about any axis perpendicular to
    the bar.  vehicle_masses: (m1, m2), kg.  cable_lengths: (l1, l2), m.
    attachments: (d1, d2), m, signed offsets along n of the cable attachment points from the
    bar's centre of mass (the experiment: (1, -1)); d1 != d2.
    """

    gravity: float
    bar_mass: float
    bar_inertia: float
    vehicle_masses: tuple[float, float]
    cable_lengths: tuple[float, float]
    attachments: tuple[float, float]


@dataclass(frozen=True)
class RigidState:
    """The state z of P&D (1), (2) (also used for its time derivative).

    p, v: (3,) bar centre of mass position (m) and velocity (m/s).  n: (3,) unit bar axis.
    omega: (3,) bar angular velocity (rad/s), nᵀω = 0.  p_uav, v_uav: (2, 3) vehicle
    positions and velocities (row 0 = uav1).
    """

    p: np.ndarray
    v: np.ndarray
    n: np.ndarray
    omega: np.ndarray
    p_uav: np.ndarray
    v_uav: np.ndarray


def plant_constants(params: RigidParams) -> tuple[float, ...]:
    """The constants the flat functions use: (g, 1/m, 1/J, 1/m1, 1/m2, l1, l2, d1, d2)."""
    m1, m2 = params.vehicle_masses
    l1, l2 = params.cable_lengths
    d1, d2 = params.attachments
    return (
        float(params.gravity),
        1.0 / params.bar_mass,
        1.0 / params.bar_inertia,
        1.0 / m1,
        1.0 / m2,
        float(l1),
        float(l2),
        float(d1),
        float(d2),
    )


def to_flat(state: RigidState) -> list[float]:
    """State as 24 floats in the order (p, v, n, ω, p1, p2, v1, v2)."""
    return [
        *map(float, state.p),
        *map(float, state.v),
        *map(float, state.n),
        *map(float, state.omega),
        *map(float, state.p_uav[0]),
        *map(float, state.p_uav[1]),
        *map(float, state.v_uav[0]),
        *map(float, state.v_uav[1]),
    ]


def from_flat(x: Sequence[float]) -> RigidState:
    """Inverse of `to_flat` (extra trailing entries are ignored)."""
    a = np.asarray(x[:24], dtype=float)
    return RigidState(
        p=a[0:3].copy(),
        v=a[3:6].copy(),
        n=a[6:9].copy(),
        omega=a[9:12].copy(),
        p_uav=a[12:18].reshape(2, 3).copy(),
        v_uav=a[18:24].reshape(2, 3).copy(),
    )


def _cable_vectors(
    p: tuple[float, float, float],
    n: tuple[float, float, float],
    p1: tuple[float, float, float],
    p2: tuple[float, float, float],
    c: Sequence[float],
) -> tuple[float, ...]:
    """q_i = p_i - (p + d_i n), from the bar's attachment point to vehicle i (3): (q_1 (3),
    q_2 (3))."""
    (px, py, pz), (nx, ny, nz), (p1x, p1y, p1z), (p2x, p2y, p2z) = p, n, p1, p2
    _g, _im, _iJ, _im1, _im2, _l1, _l2, d1, d2 = c
    return (
        p1x - px - d1 * nx, p1y - py - d1 * ny, p1z - pz - d1 * nz,
        p2x - px - d2 * nx, p2y - py - d2 * ny, p2z - pz - d2 * nz,
    )  # fmt: skip


def _tension_matrix(
    nx: float, ny: float, nz: float, n1x: float, n1y: float, n1z: float,
    n2x: float, n2y: float, n2z: float, c: Sequence[float],
) -> tuple[float, float, float]:  # fmt: skip
    """(A11, A22, A12): M_T / m of (7), corrected, for bar axis n and cable directions n_i."""
    _g, im, iJ, im1, im2, _l1, _l2, d1, d2 = c
    # a = S(n) n1, b = S(n) n2
    ax = ny * n1z - nz * n1y
    ay = nz * n1x - nx * n1z
    az = nx * n1y - ny * n1x
    bx = ny * n2z - nz * n2y
    by = nz * n2x - nx * n2z
    bz = nx * n2y - ny * n2x
    A11 = im1 + im + d1 * d1 * iJ * (ax * ax + ay * ay + az * az)
    A22 = im2 + im + d2 * d2 * iJ * (bx * bx + by * by + bz * bz)
    A12 = im * (n1x * n2x + n1y * n2y + n1z * n2z) + d1 * d2 * iJ * (ax * bx + ay * by + az * bz)
    return A11, A22, A12


def _tensions(x: Sequence[float], u: Sequence[float], c: Sequence[float]) -> tuple[float, ...]:
    """The tensions of (7), corrected, with what the vector field needs besides: (T1, T2,
    n1x, n1y, n1z, n2x, n2y, n2z, S(ω) n (3))."""
    (
        px, py, pz, vx, vy, vz, nx, ny, nz, wx, wy, wz,
        p1x, p1y, p1z, p2x, p2y, p2z, v1x, v1y, v1z, v2x, v2y, v2z,
    ) = x[:24]  # fmt: skip
    _g, _im, _iJ, im1, im2, l1, l2, d1, d2 = c
    u1x, u1y, u1z, u2x, u2y, u2z = u
    # cable unit vectors n_i of (3)
    il1 = 1.0 / l1
    il2 = 1.0 / l2
    q1x, q1y, q1z, q2x, q2y, q2z = _cable_vectors(
        (px, py, pz), (nx, ny, nz), (p1x, p1y, p1z), (p2x, p2y, p2z), c
    )
    n1x, n1y, n1z = q1x * il1, q1y * il1, q1z * il1
    n2x, n2y, n2z = q2x * il2, q2y * il2, q2z * il2
    # S(ω) n
    sx = wy * nz - wz * ny
    sy = wz * nx - wx * nz
    sz = wx * ny - wy * nx
    # relative velocities v_i - (v + d_i S(ω) n)
    r1x = v1x - vx - d1 * sx
    r1y = v1y - vy - d1 * sy
    r1z = v1z - vz - d1 * sz
    r2x = v2x - vx - d2 * sx
    r2y = v2y - vy - d2 * sy
    r2z = v2z - vz - d2 * sz
    ww = wx * wx + wy * wy + wz * wz
    # M_T / m and b / m of (7), corrected
    A11, A22, A12 = _tension_matrix(nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z, c)
    b1 = (
        im1 * (n1x * u1x + n1y * u1y + n1z * u1z)
        + (r1x * r1x + r1y * r1y + r1z * r1z) * il1
        + d1 * ww * (nx * n1x + ny * n1y + nz * n1z)
    )
    b2 = (
        im2 * (n2x * u2x + n2y * u2y + n2z * u2z)
        + (r2x * r2x + r2y * r2y + r2z * r2z) * il2
        + d2 * ww * (nx * n2x + ny * n2y + nz * n2z)
    )
    idet = 1.0 / (A11 * A22 - A12 * A12)
    T1 = (A22 * b1 - A12 * b2) * idet
    T2 = (A11 * b2 - A12 * b1) * idet
    return (T1, T2, n1x, n1y, n1z, n2x, n2y, n2z, sx, sy, sz)


def tensions_flat(
    x: Sequence[float], u: Sequence[float], c: Sequence[float]
) -> tuple[float, float]:
    """Cable tensions (T1, T2) of (7), corrected; x flat state, u = (u1, u2) 6 floats, c =
    `plant_constants`."""
    t = _tensions(x, u, c)
    return t[0], t[1]


def derivative_flat(
    x: Sequence[float], u: Sequence[float], c: Sequence[float]
) -> tuple[float, ...]:
    """The vector field Z(z, u) of (6) on the flat state (24 floats, order of `to_flat`).

    u: the vehicles' input forces (u1, u2) as 6 floats, N, world frame.  c: `plant_constants`.
    """
    (
        _px, _py, _pz, vx, vy, vz, nx, ny, nz, _wx, _wy, _wz,
        _p1x, _p1y, _p1z, _p2x, _p2y, _p2z, v1x, v1y, v1z, v2x, v2y, v2z,
    ) = x[:24]  # fmt: skip
    g, im, iJ, im1, im2, _l1, _l2, d1, d2 = c
    u1x, u1y, u1z, u2x, u2y, u2z = u
    T1, T2, n1x, n1y, n1z, n2x, n2y, n2z, sx, sy, sz = _tensions(x, u, c)
    # bar: m v' = T1 n1 + T2 n2 - m g e3
    fx = T1 * n1x + T2 * n2x
    fy = T1 * n1y + T2 * n2y
    fz = T1 * n1z + T2 * n2z
    # J ω' = S(n) (d1 T1 n1 + d2 T2 n2)
    hx = d1 * T1 * n1x + d2 * T2 * n2x
    hy = d1 * T1 * n1y + d2 * T2 * n2y
    hz = d1 * T1 * n1z + d2 * T2 * n2z
    return (
        vx, vy, vz,
        fx * im, fy * im, fz * im - g,
        sx, sy, sz,
        (ny * hz - nz * hy) * iJ, (nz * hx - nx * hz) * iJ, (nx * hy - ny * hx) * iJ,
        v1x, v1y, v1z,
        v2x, v2y, v2z,
        (u1x - T1 * n1x) * im1, (u1y - T1 * n1y) * im1, (u1z - T1 * n1z) * im1 - g,
        (u2x - T2 * n2x) * im2, (u2y - T2 * n2y) * im2, (u2z - T2 * n2z) * im2 - g,
    )  # fmt: skip


def _impulse_matrix(
    n: tuple[float, ...], e1: float, e2: float, c: Sequence[float]
) -> tuple[float, float]:
    """Solve (M_T/m) Λ = (e1, e2) for the constraint impulses Λ along the cable directions."""
    nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z = n
    A11, A22, A12 = _tension_matrix(nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z, c)
    idet = 1.0 / (A11 * A22 - A12 * A12)
    return (A22 * e1 - A12 * e2) * idet, (A11 * e2 - A12 * e1) * idet


def _impulse_response(
    A1: float, A2: float, dirs: tuple[float, ...], c: Sequence[float]
) -> tuple[float, ...]:
    """What the cable impulses Λ = (A1, A2) along n_1, n_2 do (per unit of the quantity they
    correct): the bar's translation (Λ_1 n_1 + Λ_2 n_2)/m (3), its rotation
    δθ = S(n) (d_1 Λ_1 n_1 + d_2 Λ_2 n_2)/J (3), and each vehicle's Λ_i n_i/m_i (3 + 3,
    to subtract)."""
    nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z = dirs
    _g, im, iJ, im1, im2, _l1, _l2, d1, d2 = c
    hx = d1 * A1 * n1x + d2 * A2 * n2x
    hy = d1 * A1 * n1y + d2 * A2 * n2y
    hz = d1 * A1 * n1z + d2 * A2 * n2z
    return (
        (A1 * n1x + A2 * n2x) * im, (A1 * n1y + A2 * n2y) * im, (A1 * n1z + A2 * n2z) * im,
        (ny * hz - nz * hy) * iJ, (nz * hx - nx * hz) * iJ, (nx * hy - ny * hx) * iJ,
        A1 * n1x * im1, A1 * n1y * im1, A1 * n1z * im1,
        A2 * n2x * im2, A2 * n2y * im2, A2 * n2z * im2,
    )  # fmt: skip


def _lengths_pass(q: tuple[float, ...], c: Sequence[float]) -> tuple[tuple[float, ...], bool]:
    """One mass-weighted correction of the cable lengths: q = (p (3), n (3), p1 (3), p2 (3))
    -> (the corrected q, whether the violation was large)."""
    px, py, pz, nx, ny, nz, p1x, p1y, p1z, p2x, p2y, p2z = q
    _g, _im, _iJ, _im1, _im2, l1, l2, _d1, _d2 = c
    q1x, q1y, q1z, q2x, q2y, q2z = _cable_vectors(
        (px, py, pz), (nx, ny, nz), (p1x, p1y, p1z), (p2x, p2y, p2z), c
    )
    L1 = math.sqrt(q1x * q1x + q1y * q1y + q1z * q1z)
    L2 = math.sqrt(q2x * q2x + q2y * q2y + q2z * q2z)
    n1x, n1y, n1z = q1x / L1, q1y / L1, q1z / L1
    n2x, n2y, n2z = q2x / L2, q2y / L2, q2z / L2
    dirs = (nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z)
    big = abs(L1 - l1) + abs(L2 - l2) > 1e-7
    A1, A2 = _impulse_matrix(dirs, L1 - l1, L2 - l2, c)
    r = _impulse_response(A1, A2, dirs, c)
    tx, ty, tz = r[3], r[4], r[5]
    nx, ny, nz = nx + (ty * nz - tz * ny), ny + (tz * nx - tx * nz), nz + (tx * ny - ty * nx)
    s = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    out = (
        px + r[0], py + r[1], pz + r[2], nx * s, ny * s, nz * s,
        p1x - r[6], p1y - r[7], p1z - r[8], p2x - r[9], p2y - r[10], p2z - r[11],
    )  # fmt: skip
    return out, big


def project_flat(x: Sequence[float], c: Sequence[float]) -> list[float]:
    """Project a flat state onto the constraint set (1), in the kinetic-energy metric.

    |n| = 1 by normalisation; the cable lengths and the cable velocity constraints by one
    mass-weighted correction each (the displacement/impulse the cables would apply: the
    bar's centre of mass and the total linear momentum are unchanged); nᵀω = 0 by removing
    ω's component along n (the bar has no inertia about its axis). Residuals after one pass
    are second order in the violation (RK4 drift per step is ~1e-12 m).
    """
    (
        px, py, pz, vx, vy, vz, nx, ny, nz, wx, wy, wz,
        p1x, p1y, p1z, p2x, p2y, p2z, v1x, v1y, v1z, v2x, v2y, v2z,
    ) = x[:24]  # fmt: skip
    _g, _im, _iJ, _im1, _im2, l1, l2, d1, d2 = c
    s = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    q: tuple[float, ...] = (px, py, pz, nx * s, ny * s, nz * s, p1x, p1y, p1z, p2x, p2y, p2z)
    # positions: cable lengths (one pass is second order; repeat for large violations)
    for _ in range(6):
        q, big = _lengths_pass(q, c)
        if not big:
            break
    px, py, pz, nx, ny, nz, p1x, p1y, p1z, p2x, p2y, p2z = q
    # velocities: nᵀω = 0, then the cables' velocity constraints
    wn = wx * nx + wy * ny + wz * nz
    wx -= wn * nx
    wy -= wn * ny
    wz -= wn * nz
    q1x, q1y, q1z, q2x, q2y, q2z = _cable_vectors(
        (px, py, pz), (nx, ny, nz), (p1x, p1y, p1z), (p2x, p2y, p2z), c
    )
    n1x, n1y, n1z = q1x / l1, q1y / l1, q1z / l1
    n2x, n2y, n2z = q2x / l2, q2y / l2, q2z / l2
    sx = wy * nz - wz * ny
    sy = wz * nx - wx * nz
    sz = wx * ny - wy * nx
    e1 = (v1x - vx - d1 * sx) * n1x + (v1y - vy - d1 * sy) * n1y + (v1z - vz - d1 * sz) * n1z
    e2 = (v2x - vx - d2 * sx) * n2x + (v2y - vy - d2 * sy) * n2y + (v2z - vz - d2 * sz) * n2z
    dirs = (nx, ny, nz, n1x, n1y, n1z, n2x, n2y, n2z)
    A1, A2 = _impulse_matrix(dirs, e1, e2, c)
    r = _impulse_response(A1, A2, dirs, c)
    return [
        px, py, pz, vx + r[0], vy + r[1], vz + r[2], nx, ny, nz, wx + r[3], wy + r[4], wz + r[5],
        p1x, p1y, p1z, p2x, p2y, p2z,
        v1x - r[6], v1y - r[7], v1z - r[8], v2x - r[9], v2y - r[10], v2z - r[11],
    ]  # fmt: skip


def _forces_flat(forces: np.ndarray) -> tuple[float, ...]:
    f = np.asarray(forces, dtype=float).reshape(6)
    return tuple(f.tolist())


def cable_tensions(state: RigidState, forces: np.ndarray, params: RigidParams) -> np.ndarray:
    """(2,) cable tensions T1, T2 (N) of (7), corrected; forces (2, 3) N on the vehicles."""
    x = np.array(to_flat(state))
    return np.array(compiled_tensions()(x, _forces_flat(forces), plant_constants(params)))


def derivative(t: float, state: RigidState, forces: np.ndarray, params: RigidParams) -> RigidState:
    """The vector field Z(z, u) of (6) with (7), corrected, as a RigidState of derivatives
    (p -> p', v -> v', n -> n', omega -> ω', p_uav -> v_i, v_uav -> v_i'); t is not used
    (the field is autonomous)."""
    x = np.array(to_flat(state))
    return from_flat(compiled_derivative()(x, _forces_flat(forces), plant_constants(params)))


def project(state: RigidState, params: RigidParams) -> RigidState:
    """The state projected onto the constraint set (1) (see `project_flat`)."""
    return from_flat(compiled_project()(np.array(to_flat(state)), plant_constants(params)))


def cable_directions(state: RigidState, params: RigidParams) -> np.ndarray:
    """(2, 3) the cables' unit vectors n_i of (3), from attachment point to vehicle."""
    q = state.p_uav - (state.p[None, :] + np.outer(params.attachments, state.n))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def equilibrium(
    params: RigidParams, p_star: np.ndarray, n_star: np.ndarray
) -> tuple[RigidState, np.ndarray]:
    """The equilibrium (8) with input (9), moved by Remark 1 to any p* and horizontal n*.

    The bar hangs at p* along n*, each vehicle straight above its attachment point at the
    cable's length, all at rest; the forces (2, 3) N are vertical (R u = u for vertical u):
    u1 = (m1 + m d2/(d2 - d1)) g e3, u2 = (m2 + m d1/(d1 - d2)) g e3.
    """
    p = np.asarray(p_star, dtype=float).reshape(3)
    n = np.asarray(n_star, dtype=float).reshape(3)
    if abs(n[2]) > 1e-12:
        raise ValueError("Remark 1 needs a horizontal n* (e3ᵀn* = 0)")
    n = n / np.linalg.norm(n)
    (d1, d2), (l1, l2) = params.attachments, params.cable_lengths
    m, (m1, m2), g = params.bar_mass, params.vehicle_masses, params.gravity
    e3 = np.array([0.0, 0.0, 1.0])
    state = RigidState(
        p=p.copy(),
        v=np.zeros(3),
        n=n.copy(),
        omega=np.zeros(3),
        p_uav=np.stack((p + d1 * n + l1 * e3, p + d2 * n + l2 * e3)),
        v_uav=np.zeros((2, 3)),
    )
    forces = np.stack(((m1 + m * d2 / (d2 - d1)) * g * e3, (m2 + m * d1 / (d1 - d2)) * g * e3))
    return state, forces


def step_flat(
    x: np.ndarray,
    u0: Sequence[float],
    u_half: Sequence[float],
    u1: Sequence[float],
    h: float,
    c: Sequence[float],
) -> np.ndarray:
    """One RK4 step of (6) (`sitl.model.rk4.rk4_step` with `derivative_flat`) and the
    projection onto (1) (`project_flat`) of the flat state x (24,); u0, u_half, u1: the
    inputs (6 floats, N) at the step's start, middle and end. Returns a new (24,) array."""
    z = project_flat(rk4_step(x, u0, u_half, u1, h, c), c)
    out = np.empty(24)
    for i in range(24):
        out[i] = z[i]
    return out


@functools.cache
def _compiled_tensions_core() -> Callable[..., tuple[float, ...]]:
    matrix = compiled(_tension_matrix)
    return compiled(_tensions, _tension_matrix=matrix, _cable_vectors=compiled(_cable_vectors))


@functools.cache
def compiled_derivative() -> Callable[..., tuple[float, ...]]:
    """`derivative_flat` compiled (x (24,) array, u 6 floats, c `plant_constants`)."""
    return compiled(derivative_flat, _tensions=_compiled_tensions_core())


@functools.cache
def compiled_tensions() -> Callable[..., tuple[float, float]]:
    """`tensions_flat` compiled."""
    return compiled(tensions_flat, _tensions=_compiled_tensions_core())


@functools.cache
def compiled_project() -> Callable[..., list[float]]:
    """`project_flat` compiled (x (24,) array, c `plant_constants`) -> 24 floats."""
    impulses = compiled(_impulse_matrix, _tension_matrix=compiled(_tension_matrix))
    response = compiled(_impulse_response)
    vectors = compiled(_cable_vectors)
    lengths = compiled(
        _lengths_pass,
        _impulse_matrix=impulses,
        _impulse_response=response,
        _cable_vectors=vectors,
    )
    return compiled(
        project_flat,
        _impulse_matrix=impulses,
        _impulse_response=response,
        _lengths_pass=lengths,
        _cable_vectors=vectors,
    )


@functools.cache
def compiled_step() -> Callable[..., np.ndarray]:
    """The compiled `step_flat`: (x (24,) array, u0, u_half, u1 (6 floats each, N), h s,
    c `plant_constants` tuple) -> (24,) array. Built on first use."""
    return compiled(
        step_flat,
        rk4_step=compiled(rk4_step, derivative=compiled_derivative()),
        project_flat=compiled_project(),
    )
