"""Elastic-cable model of two aerial robots carrying a rigid load (T (1)-(2)), ground contact.

World frame z up (e3), SI units. Read with the corrections of docs/errata.md:

- cable i is a unilateral spring, f_i = k_i max(|l_i| - l0_i, 0) l_i/|l_i| with
  l_i = p_Ri - b_i, b_i = p_L + R_L ^L b_i: the force on the load at B_i; robot i feels -f_i (1).
  An optional damping c_i d|l_i|/dt acts only while the cable is taut (default 0, the paper's
  model); the tension is clipped at 0 so a slack-going cable never pushes.
- the load is a rigid body: m_L p_L'' = -m_L g e3 + Σ f_i,  R_L' = R_L S(ω_L),
  J_L ω_L' = -ω_L × J_L ω_L - B_L ω_L + Σ S(^L b_i) R_Lᵀ f_i  (ω_L in the load frame, B_L
  a diagonal damping, J_L diagonal).
- robots, one of two models (`ElasticParams.robot_model`):
  ``"double_integrator"``: the paper's closed-loop position-controlled robot, v_R' = u_R (2),
  the input is the acceleration; the robot does not feel the cable (its position controller
  rejects it) and does not touch the ground;
  ``"attitude_loop"``: a point mass with thrust T_i along its thrust direction r_i,
  m_Ri v_Ri' = T_i r_i - m_Ri g e3 - f_i - d_R v_Ri + contact, and the attitude inner loop of
  P&D (36), r_i' = k_θ (r_i × r_di) × r_i, with T_i and the target direction r_di as inputs.
- ground contact at z = 0 (optional): a penalty spring-damper, F_n = max(0, k_g δ - c_g δ'),
  with δ the penetration, and regularised Coulomb friction, F_t = -μ F_n v_t/sqrt(|v_t|² + ε²).
  The load touches at its attachment points B_i (the bar's ends) lifted by `load_rest_height`,
  a vehicle at its position p_Ri lifted by `vehicle_rest_height` (landing gear).

Every function broadcasts over leading batch axes: a state whose fields carry shape
(..., 3), (..., 3, 3), (..., 2, 3) simulates many initial conditions at once. For one state,
`step_flat` is `step` on 36 flat floats with a compiled (numba) RK4: the same numbers, bit
for bit (the flat functions at the end of this module).

Step size (measured with `table1_params()`): airborne, RK4 at dt = 0.01 s keeps the cable
modes (≈ 6.7 rad/s) accurate: energy drift ≈ 2e-9 J/s with taut cables, ≈ 4e-6 J/s when a
cable goes slack and snaps taut (the tension is only C⁰ in its derivative); with ground contact
(k_g = 1e4 N/m, c_g = 200 N s/m, μ = 0.5, ε = 0.01 m/s) use dt ≤ 2e-3 s: the regularised
friction (slope μ F_n/ε) makes RK4 unstable above ≈ 5e-3 s; at 1e-3 and 2e-3 s a sliding
drop comes to rest within 0.2 mm of the same place.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from fractions import Fraction
from typing import Any

import numpy as np

from mocap.geometry import rotation_zyx
from sitl.model.compiled import compiled

__all__ = [
    "N_FLAT",
    "ElasticInputs",
    "ElasticParams",
    "ElasticState",
    "attachment_points",
    "cable_forces",
    "cable_forces_flat",
    "compiled_cable_forces",
    "compiled_rk4",
    "derivative",
    "derivative_flat",
    "fma",
    "from_flat",
    "fused_multiply_add",
    "hover_state",
    "inputs_flat",
    "matmul_fuses",
    "mechanical_energy",
    "on_floor_state",
    "plant_constants",
    "project_rotation",
    "rk4_step_flat",
    "stack_states",
    "step",
    "step_flat",
    "table1_params",
    "to_flat",
]

_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class ElasticParams:
    """Physical parameters of the elastic-cable system (T Section II, Table I).

    gravity: m/s².  load_mass: m_L, kg.  load_inertia: diagonal of J_L, kg m², load frame.
    load_damping: diagonal of B_L, N m s (not in Table I: errata).  attachments: ^L b_i,
    ((3,), (3,)) m, load frame.  stiffness: k_i, N/m.  rest_lengths: l0_i, m.
    cable_damping: c_i, N s/m, only while taut (0 = the paper's model).
    robot_model: ``"double_integrator"`` or ``"attitude_loop"`` (see the module docstring).
    robot_masses: m_Ri, kg.  robot_drag: d_R, N s/m, linear drag on attitude-loop robots.
    attitude_gain: k_θ of P&D (36), 1/s.  ground: contact with the floor z = 0 on or off.
    ground_stiffness: k_g, N/m per contact point.  ground_damping: c_g, N s/m per point.
    friction: μ.  friction_speed: ε, m/s, the regularisation of Coulomb friction.
    vehicle_rest_height: m, height of p_Ri when a vehicle stands on the floor.
    load_rest_height: m, height of B_i when the load lies on the floor.
    """

    gravity: float = 9.81
    load_mass: float = 0.9
    load_inertia: tuple[float, float, float] = (0.112, 5.681, 5.681)
    load_damping: tuple[float, float, float] = (0.1, 2.0, 2.0)
    attachments: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.433, 0.0, 0.0),
        (-0.433, 0.0, 0.0),
    )
    stiffness: tuple[float, float] = (20.0, 20.0)
    rest_lengths: tuple[float, float] = (1.0, 1.0)
    cable_damping: tuple[float, float] = (0.0, 0.0)
    robot_model: str = "double_integrator"
    robot_masses: tuple[float, float] = (1.02, 0.993)
    robot_drag: float = 0.0
    attitude_gain: float = 10.0
    ground: bool = False
    ground_stiffness: float = 1.0e4
    ground_damping: float = 200.0
    friction: float = 0.5
    friction_speed: float = 0.01
    vehicle_rest_height: float = 0.1
    load_rest_height: float = 0.0

    def __post_init__(self) -> None:
        if self.robot_model not in ("double_integrator", "attitude_loop"):
            raise ValueError(f"robot_model: {self.robot_model!r} is not a known robot model")


def table1_params(**changes: Any) -> ElasticParams:
    """Table I of T (the defaults of `ElasticParams`), with `changes` applied."""
    return replace(ElasticParams(), **changes)


@dataclass(frozen=True)
class ElasticState:
    """State of the elastic-cable system; every field may carry leading batch axes.

    p_load, v_load: (..., 3) load CoM position p_L (m) and velocity (m/s), world.
    rot_load: (..., 3, 3) R_L, load to world.  w_load: (..., 3) ω_L, load frame, rad/s.
    p_robots, v_robots: (..., 2, 3) robot (cable attachment A_i) positions p_Ri and
    velocities, world.  thrust_dirs: (..., 2, 3) unit thrust directions r_i (attitude-loop
    robots; carried unchanged otherwise).
    """

    p_load: np.ndarray
    v_load: np.ndarray
    rot_load: np.ndarray
    w_load: np.ndarray
    p_robots: np.ndarray
    v_robots: np.ndarray
    thrust_dirs: np.ndarray


def stack_states(states: list[ElasticState]) -> ElasticState:
    """One batched state (leading axis = index in `states`) for simulating many at once."""
    return ElasticState(
        *(np.stack([getattr(s, f.name) for s in states]) for f in fields(ElasticState))
    )


def _zeros23() -> np.ndarray:
    return np.zeros((2, 3))


def _up23() -> np.ndarray:
    return np.tile(_E3, (2, 1))


@dataclass(frozen=True)
class ElasticInputs:
    """Inputs of one step (held constant over it); fields broadcast against the state.

    acceleration: (..., 2, 3) u_R of (2), m/s², double-integrator robots.
    thrust: (..., 2) T_i, N, and direction: (..., 2, 3) the attitude loop's target r_di
    (normalised here; a zero vector holds the current r_i), attitude-loop robots.
    load_force: (..., 3) N, world, and load_torque: (..., 3) N m, load frame: disturbances.
    """

    acceleration: np.ndarray = field(default_factory=_zeros23)
    thrust: np.ndarray = field(default_factory=lambda: np.zeros(2))
    direction: np.ndarray = field(default_factory=_up23)
    load_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    load_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))


InputsLike = ElasticInputs | Callable[[float, ElasticState], ElasticInputs]


def attachment_points(state: ElasticState, params: ElasticParams) -> np.ndarray:
    """b_i = p_L + R_L ^L b_i, (..., 2, 3), world (T Section II)."""
    lb = np.asarray(params.attachments, dtype=float)
    return state.p_load[..., None, :] + np.einsum("...ij,kj->...ki", state.rot_load, lb)


def _tensions(state: ElasticState, params: ElasticParams) -> tuple[np.ndarray, ...]:
    """(f (..., 2, 3), unit n_i, b_i, b_i') with the unilateral tension of (1)."""
    lb = np.asarray(params.attachments, dtype=float)
    Rb = np.einsum("...ij,kj->...ki", state.rot_load, lb)
    b = state.p_load[..., None, :] + Rb
    # b_i' = v_L + R_L (ω_L × ^L b_i)
    wxb = _cross(state.w_load[..., None, :], lb)
    bdot = state.v_load[..., None, :] + np.einsum("...ij,...kj->...ki", state.rot_load, wxb)
    ell = state.p_robots - b
    length = np.linalg.norm(ell, axis=-1)
    n = ell / np.maximum(length, 1e-12)[..., None]
    stretch = length - np.asarray(params.rest_lengths)
    rate = np.einsum("...i,...i->...", n, state.v_robots - bdot)
    t = np.asarray(params.stiffness) * stretch + np.asarray(params.cable_damping) * rate
    t = np.where(stretch > 0.0, np.maximum(t, 0.0), 0.0)
    return t[..., None] * n, n, b, bdot


def cable_forces(state: ElasticState, params: ElasticParams) -> np.ndarray:
    """f_i of (1), (..., 2, 3), N, world: the force of cable i on the load at B_i."""
    return _tensions(state, params)[0]


def _contact(height: np.ndarray, vel: np.ndarray, rest: float, params: ElasticParams) -> np.ndarray:
    """Penalty normal force and regularised Coulomb friction at points of height `height`
    (...,) and velocity `vel` (..., 3); zero where the point is above `rest`."""
    depth = rest - height
    fn = np.maximum(params.ground_stiffness * depth - params.ground_damping * vel[..., 2], 0.0)
    fn = np.where(depth > 0.0, fn, 0.0)
    vt = vel[..., :2]
    speed = np.sqrt(np.sum(vt * vt, axis=-1) + params.friction_speed**2)
    ft = -(params.friction * fn / speed)[..., None] * vt
    return np.concatenate((ft, fn[..., None]), axis=-1)


def derivative(
    t: float, state: ElasticState, inputs: ElasticInputs, params: ElasticParams
) -> ElasticState:
    """Time derivative of the state (T (1)-(2), P&D (36), ground contact); the returned
    record's fields hold p_L', v_L', R_L' (= R_L S(ω_L)), ω_L', p_R', v_R', r_i'."""
    g = params.gravity
    f, _, _, bdot = _tensions(state, params)
    lb = np.asarray(params.attachments, dtype=float)
    # load: forces at B_i in the world frame
    force_at_b = f
    if params.ground:
        bz = attachment_points(state, params)[..., 2]
        force_at_b = f + _contact(bz, bdot, params.load_rest_height, params)
    m_L = params.load_mass
    a_L = -g * _E3 + (np.sum(force_at_b, axis=-2) + inputs.load_force) / m_L
    J = np.asarray(params.load_inertia)
    w = state.w_load
    local = np.einsum("...ji,...kj->...ki", state.rot_load, force_at_b)  # R_Lᵀ F_i
    torque = np.sum(_cross(lb, local), axis=-2) + inputs.load_torque
    torque = torque - _cross(w, J * w) - np.asarray(params.load_damping) * w
    dw = torque / J
    dR = state.rot_load @ _skew(w)
    if params.robot_model == "double_integrator":
        a_R = np.broadcast_to(inputs.acceleration, state.v_robots.shape)
        dr = np.zeros_like(state.thrust_dirs)
    else:
        m_R = np.asarray(params.robot_masses)[:, None]
        thrust = np.asarray(inputs.thrust)[..., None] * state.thrust_dirs
        force = thrust - f - params.robot_drag * state.v_robots
        if params.ground:
            force = force + _contact(
                state.p_robots[..., 2], state.v_robots, params.vehicle_rest_height, params
            )
        a_R = force / m_R - g * _E3
        rd = np.asarray(inputs.direction, dtype=float)
        nrd = np.linalg.norm(rd, axis=-1, keepdims=True)
        rd = np.where(nrd > 1e-9, rd / np.maximum(nrd, 1e-12), state.thrust_dirs)
        dr = params.attitude_gain * _cross(_cross(state.thrust_dirs, rd), state.thrust_dirs)
    return ElasticState(state.v_load, a_L, dR, dw, state.v_robots, a_R, dr)


def _skew(w: np.ndarray) -> np.ndarray:
    """Batched S(w), (..., 3, 3)."""
    out = np.zeros((*w.shape, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched a × b over the last axis (np.cross is slow for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _add(x: ElasticState, dx: ElasticState, h: float) -> ElasticState:
    return ElasticState(
        x.p_load + h * dx.p_load,
        x.v_load + h * dx.v_load,
        x.rot_load + h * dx.rot_load,
        x.w_load + h * dx.w_load,
        x.p_robots + h * dx.p_robots,
        x.v_robots + h * dx.v_robots,
        x.thrust_dirs + h * dx.thrust_dirs,
    )


def _orthonormalise(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to R (polar factor via SVD)."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def step(
    state: ElasticState, inputs: InputsLike, dt: float, params: ElasticParams, t: float = 0.0
) -> ElasticState:
    """One classical RK4 step of length dt (s), then R_L projected back onto SO(3) and r_i
    renormalised. `inputs` is either held over the step or a function (t, state) -> inputs
    evaluated at every stage (for a continuous closed loop such as T (4))."""

    def f(tt: float, x: ElasticState) -> ElasticState:
        u = inputs(tt, x) if callable(inputs) else inputs
        return derivative(tt, x, u, params)

    k1 = f(t, state)
    k2 = f(t + 0.5 * dt, _add(state, k1, 0.5 * dt))
    k3 = f(t + 0.5 * dt, _add(state, k2, 0.5 * dt))
    k4 = f(t + dt, _add(state, k3, dt))
    out = _add(state, k1, dt / 6.0)
    out = _add(out, k2, dt / 3.0)
    out = _add(out, k3, dt / 3.0)
    out = _add(out, k4, dt / 6.0)
    r = out.thrust_dirs / np.linalg.norm(out.thrust_dirs, axis=-1, keepdims=True)
    return replace(out, rot_load=_orthonormalise(out.rot_load), thrust_dirs=r)


def mechanical_energy(state: ElasticState, params: ElasticParams) -> np.ndarray:
    """Kinetic + gravitational energy of the load and the attitude-loop robots plus the
    cables' elastic energy ½ k_i max(|l_i| - l0_i, 0)², J (..., ); with double-integrator
    robots their terms are left out (their motion is imposed). Ground contact not included."""
    g = params.gravity
    e = (
        0.5 * params.load_mass * np.sum(state.v_load**2, axis=-1)
        + params.load_mass * g * (state.p_load[..., 2])
    )
    e = e + 0.5 * np.sum(np.asarray(params.load_inertia) * state.w_load**2, axis=-1)
    b = attachment_points(state, params)
    stretch = np.maximum(
        np.linalg.norm(state.p_robots - b, axis=-1) - np.asarray(params.rest_lengths), 0.0
    )
    e = e + 0.5 * np.sum(np.asarray(params.stiffness) * stretch**2, axis=-1)
    if params.robot_model == "attitude_loop":
        m_R = np.asarray(params.robot_masses)
        e = e + np.sum(0.5 * m_R * np.sum(state.v_robots**2, axis=-1), axis=-1)
        e = e + np.sum(m_R * g * state.p_robots[..., 2], axis=-1)
    return e


def hover_state(
    params: ElasticParams,
    position: np.ndarray,
    rotation: np.ndarray,
    forces: np.ndarray | None = None,
) -> ElasticState:
    """The load at rest at (`position`, `rotation`) with the robots where cables carrying
    `forces` (2, 3) (default: half the load weight each, vertical) put them (T (7)); thrust
    directions along the forces the robots must apply to hold still."""
    p = np.asarray(position, dtype=float)
    R = np.asarray(rotation, dtype=float)
    if forces is None:
        forces = np.tile(0.5 * params.load_mass * params.gravity * _E3, (2, 1))
    f = np.asarray(forces, dtype=float)
    tension = np.linalg.norm(f, axis=-1)
    n = f / tension[:, None]
    b = p + (R @ np.asarray(params.attachments, dtype=float).T).T
    length = tension / np.asarray(params.stiffness) + np.asarray(params.rest_lengths)
    p_R = b + length[:, None] * n
    need = f + np.asarray(params.robot_masses)[:, None] * params.gravity * _E3
    r = need / np.linalg.norm(need, axis=-1, keepdims=True)
    return ElasticState(p, np.zeros(3), R, np.zeros(3), p_R, np.zeros((2, 3)), r)


def on_floor_state(
    params: ElasticParams,
    bar_position_xy: tuple[float, float] = (0.0, 0.0),
    bar_yaw: float = 0.0,
    robot_offset: float = 0.5,
) -> ElasticState:
    """Everything at rest on the floor with slack cables: the load level with its yaw
    `bar_yaw` (rad), its attachment points at `load_rest_height`; each robot standing at
    `vehicle_rest_height`, `robot_offset` (m) beyond its attachment point along the load
    axis (choose it so that the cable is slack: |l_i| < l0_i)."""
    R = rotation_zyx(0.0, 0.0, bar_yaw)
    lb = np.asarray(params.attachments, dtype=float)
    p = np.array([bar_position_xy[0], bar_position_xy[1], params.load_rest_height])
    p = p - np.array([0.0, 0.0, float(np.mean((R @ lb.T)[2]))])
    b = p + (R @ lb.T).T
    out = b - p
    out = out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)
    p_R = b + robot_offset * out
    p_R[:, 2] = params.vehicle_rest_height
    length = np.linalg.norm(p_R - b, axis=-1)
    if np.any(length >= np.asarray(params.rest_lengths)):
        raise ValueError("on_floor_state: robot_offset leaves a cable taut; choose it smaller")
    return ElasticState(p, np.zeros(3), R, np.zeros(3), p_R, np.zeros((2, 3)), np.tile(_E3, (2, 1)))


# --- the world's step as a compiled kernel ---------------------------------------------------
# One unbatched state as 36 floats (`to_flat`): p_L, v_L, R_L (row-major), ω_L, p_R1, p_R2,
# v_R1, v_R2, r_1, r_2; the inputs as 14 floats (`inputs_flat`): T_1, T_2, r_d1, r_d2, load
# force, load torque; the parameters as `plant_constants`. The flat functions repeat the
# arithmetic of `derivative` and `step` operation for operation, in the order numpy 2 takes
# on x86-64 (SIMD): an einsum over a contiguous axis of 3 sums (p0 + p2) + p1, one over a
# strided axis p0 + p1 + p2, and the 3x3 matmul (BLAS) is a chain of multiply-adds, fused
# where the BLAS fuses them (`matmul_fuses`); so they give the same bits
# (tests/sitl/model/test_elastic.py compares them). numpy's SVD, which projects R_L back
# onto SO(3), has no compiled twin and stays numpy.

N_FLAT = 36
"""Floats in a flat state (`to_flat`)."""


def plant_constants(params: ElasticParams) -> np.ndarray:
    """The constants of the flat functions, (32,): g, m_L, J_L (3), B_L (3), ^L b_1, ^L b_2,
    k_i (2), l0_i (2), c_i (2), m_Ri (2), d_R, k_θ, ground (1.0 or 0.0), k_g, c_g, μ, ε²,
    vehicle rest height, load rest height, and 1.0 if numpy's matmul fuses multiply-adds
    here (`matmul_fuses`) else 0.0. Attitude-loop robots only."""
    if params.robot_model != "attitude_loop":
        raise ValueError("plant_constants: the flat step has attitude-loop robots only")
    p = params
    return np.array(
        [
            p.gravity,
            p.load_mass,
            *p.load_inertia,
            *p.load_damping,
            *p.attachments[0],
            *p.attachments[1],
            *p.stiffness,
            *p.rest_lengths,
            *p.cable_damping,
            *p.robot_masses,
            p.robot_drag,
            p.attitude_gain,
            1.0 if p.ground else 0.0,
            p.ground_stiffness,
            p.ground_damping,
            p.friction,
            p.friction_speed**2,
            p.vehicle_rest_height,
            p.load_rest_height,
            1.0 if matmul_fuses() else 0.0,
        ],
        dtype=float,
    )


@functools.cache
def matmul_fuses() -> bool:
    """Whether numpy's 3x3 matmul (its BLAS) sums with fused multiply-adds on this machine
    (OpenBLAS on x86-64 with FMA does; without FMA, or another BLAS, it may not): the probe
    row (1, 1 + 2⁻⁵², 0) times the column (-1, 1 - 2⁻⁵², 0) is -2⁻¹⁰⁴ fused, 0 unfused."""
    a, b = np.zeros((3, 3)), np.zeros((3, 3))
    a[0, :2] = (1.0, 1.0 + 2.0**-52)
    b[:2, 0] = (-1.0, 1.0 - 2.0**-52)
    return bool((a @ b)[0, 0] != 0.0)


def to_flat(state: ElasticState) -> np.ndarray:
    """An unbatched state as its 36 floats (see above)."""
    x = state
    parts = (x.p_load, x.v_load, x.rot_load, x.w_load, x.p_robots, x.v_robots, x.thrust_dirs)
    return np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts])


def from_flat(x: np.ndarray) -> ElasticState:
    """The state of 36 floats (copies)."""
    a = np.array(x[:N_FLAT], dtype=float)
    return ElasticState(
        a[0:3],
        a[3:6],
        a[6:15].reshape(3, 3),
        a[15:18],
        a[18:24].reshape(2, 3),
        a[24:30].reshape(2, 3),
        a[30:36].reshape(2, 3),
    )


def inputs_flat(inputs: ElasticInputs) -> np.ndarray:
    """Unbatched attitude-loop inputs as 14 floats: T_1, T_2, r_d1, r_d2, load force, torque."""
    u = inputs
    parts = (u.thrust, u.direction, u.load_force, u.load_torque)
    return np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts])


def fma(a: float, b: float, c: float) -> float:
    """a b + c rounded once (IEEE fused multiply-add), as numpy's BLAS matmul computes; the
    compiled kernels use the processor's instruction."""
    if _math_fma is not None:
        return _math_fma(a, b, c)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return a * b + c
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    return float(exact) if exact != 0 else a * b + c  # a zero keeps IEEE's sign of zero


_math_fma: Callable[[float, float, float], float] | None = getattr(math, "fma", None)


def _contact_flat(
    height: float, vx: float, vy: float, vz: float, rest: float, c: np.ndarray
) -> tuple[float, float, float]:
    """`_contact` at one point: (F_t x, F_t y, F_n), N."""
    depth = rest - height
    fn = c[25] * depth - c[26] * vz
    fn = fn if (fn >= 0.0 or fn != fn) else 0.0
    fn = fn if depth > 0.0 else 0.0
    speed = math.sqrt((vx * vx + vy * vy) + c[28])
    s = -(c[27] * fn / speed)
    return s * vx, s * vy, fn


def _cable_flat(x: np.ndarray, c: np.ndarray, k: int) -> tuple[float, ...]:
    """`_tensions` for cable k of a flat state: (f_k (3), the height of b_k, b_k' (3))."""
    R = x[6:15]
    w0, w1, w2 = x[15], x[16], x[17]
    l0, l1, l2 = c[8 + 3 * k], c[9 + 3 * k], c[10 + 3 * k]
    # b_i = p_L + R_L ^L b_i;  b_i' = v_L + R_L (ω_L × ^L b_i)
    rb0 = (R[0] * l0 + R[2] * l2) + R[1] * l1
    rb1 = (R[3] * l0 + R[5] * l2) + R[4] * l1
    rb2 = (R[6] * l0 + R[8] * l2) + R[7] * l1
    b0, b1, b2 = x[0] + rb0, x[1] + rb1, x[2] + rb2
    c0, c1, c2 = w1 * l2 - w2 * l1, w2 * l0 - w0 * l2, w0 * l1 - w1 * l0
    bd0 = x[3] + ((R[0] * c0 + R[2] * c2) + R[1] * c1)
    bd1 = x[4] + ((R[3] * c0 + R[5] * c2) + R[4] * c1)
    bd2 = x[5] + ((R[6] * c0 + R[8] * c2) + R[7] * c1)
    e0, e1, e2 = x[18 + 3 * k] - b0, x[19 + 3 * k] - b1, x[20 + 3 * k] - b2
    length = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    den = 1e-12 if length < 1e-12 else length  # np.maximum's choice (NaN stays NaN)
    n0, n1, n2 = e0 / den, e1 / den, e2 / den
    stretch = length - c[16 + k]
    q0, q1, q2 = x[24 + 3 * k] - bd0, x[25 + 3 * k] - bd1, x[26 + 3 * k] - bd2
    rate = (n0 * q0 + n2 * q2) + n1 * q1
    t = c[14 + k] * stretch + c[18 + k] * rate
    t = (t if (t >= 0.0 or t != t) else 0.0) if stretch > 0.0 else 0.0
    return t * n0, t * n1, t * n2, b2, bd0, bd1, bd2


def cable_forces_flat(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """`cable_forces` of a flat state, (6,): f_1, f_2 (N, world)."""
    out = np.empty(6)
    for k in range(2):
        f0, f1, f2, _, _, _, _ = _cable_flat(x, c, k)
        out[3 * k], out[3 * k + 1], out[3 * k + 2] = f0, f1, f2
    return out


def derivative_flat(x: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """`derivative` on flat arrays (x (36,), u (14,), c `plant_constants`) -> (36,)."""
    d = np.empty(36)
    R = x[6:15]
    w0, w1, w2 = x[15], x[16], x[17]
    g, m_L = c[0], c[1]
    fb = np.empty(6)  # forces at B_i, world
    for k in range(2):
        f0, f1, f2, b2, bd0, bd1, bd2 = _cable_flat(x, c, k)
        fb[3 * k], fb[3 * k + 1], fb[3 * k + 2] = f0, f1, f2
        if c[24] != 0.0:
            g0, g1, g2 = _contact_flat(b2, bd0, bd1, bd2, c[30], c)
            fb[3 * k], fb[3 * k + 1], fb[3 * k + 2] = f0 + g0, f1 + g1, f2 + g2
        # robot i: m_Ri v_Ri' = T_i r_i - f_i - d_R v_Ri (+ contact)
        r0, r1, r2 = x[30 + 3 * k], x[31 + 3 * k], x[32 + 3 * k]
        T = u[k]
        v0, v1, v2 = x[24 + 3 * k], x[25 + 3 * k], x[26 + 3 * k]
        h0 = (T * r0 - f0) - c[22] * v0
        h1 = (T * r1 - f1) - c[22] * v1
        h2 = (T * r2 - f2) - c[22] * v2
        if c[24] != 0.0:
            g0, g1, g2 = _contact_flat(x[20 + 3 * k], v0, v1, v2, c[29], c)
            h0, h1, h2 = h0 + g0, h1 + g1, h2 + g2
        m = c[20 + k]
        d[18 + 3 * k], d[19 + 3 * k], d[20 + 3 * k] = v0, v1, v2
        d[24 + 3 * k], d[25 + 3 * k], d[26 + 3 * k] = h0 / m, h1 / m, h2 / m - g
        # P&D (36): r_i' = k_θ (r_i × r_di) × r_i, r_di normalised (0: hold r_i)
        a0, a1, a2 = u[2 + 3 * k], u[3 + 3 * k], u[4 + 3 * k]
        nrd = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if nrd > 1e-9:
            den = 1e-12 if nrd < 1e-12 else nrd
            a0, a1, a2 = a0 / den, a1 / den, a2 / den
        else:
            a0, a1, a2 = r0, r1, r2
        s0, s1, s2 = r1 * a2 - r2 * a1, r2 * a0 - r0 * a2, r0 * a1 - r1 * a0
        kt = c[23]
        d[30 + 3 * k] = kt * (s1 * r2 - s2 * r1)
        d[31 + 3 * k] = kt * (s2 * r0 - s0 * r2)
        d[32 + 3 * k] = kt * (s0 * r1 - s1 * r0)
    # load: m_L p_L'' = -m_L g e3 + Σ F_i + load force
    d[0], d[1], d[2] = x[3], x[4], x[5]
    d[3] = ((fb[0] + fb[3]) + u[8]) / m_L
    d[4] = ((fb[1] + fb[4]) + u[9]) / m_L
    d[5] = -g + ((fb[2] + fb[5]) + u[10]) / m_L
    # J_L ω' = Σ ^L b_i × R_Lᵀ F_i + torque - ω × J_L ω - B_L ω
    tq0, tq1, tq2 = 0.0, 0.0, 0.0
    for k in range(2):
        l0, l1, l2 = c[8 + 3 * k], c[9 + 3 * k], c[10 + 3 * k]
        F0, F1, F2 = fb[3 * k], fb[3 * k + 1], fb[3 * k + 2]
        o0 = R[0] * F0 + R[3] * F1 + R[6] * F2
        o1 = R[1] * F0 + R[4] * F1 + R[7] * F2
        o2 = R[2] * F0 + R[5] * F1 + R[8] * F2
        x0, x1, x2 = l1 * o2 - l2 * o1, l2 * o0 - l0 * o2, l0 * o1 - l1 * o0
        if k == 0:
            tq0, tq1, tq2 = x0, x1, x2
        else:
            tq0, tq1, tq2 = tq0 + x0, tq1 + x1, tq2 + x2
    J0, J1, J2 = c[2], c[3], c[4]
    j0, j1, j2 = J0 * w0, J1 * w1, J2 * w2
    tq0 = ((tq0 + u[11]) - (w1 * j2 - w2 * j1)) - c[5] * w0
    tq1 = ((tq1 + u[12]) - (w2 * j0 - w0 * j2)) - c[6] * w1
    tq2 = ((tq2 + u[13]) - (w0 * j1 - w1 * j0)) - c[7] * w2
    d[15], d[16], d[17] = tq0 / J0, tq1 / J1, tq2 / J2
    # R_L' = R_L S(ω_L), as numpy's matmul: Σ_k R_ik S_kj, k = 0, 1, 2, by fused multiply-adds
    # where its BLAS fuses them (c[31])
    fused = c[31] != 0.0
    for i in range(3):
        a0, a1, a2 = R[3 * i], R[3 * i + 1], R[3 * i + 2]
        if fused:
            d[6 + 3 * i] = fma(a2, -w1, fma(a1, w2, fma(a0, 0.0, 0.0)))
            d[7 + 3 * i] = fma(a2, w0, fma(a1, 0.0, fma(a0, -w2, 0.0)))
            d[8 + 3 * i] = fma(a2, 0.0, fma(a1, -w0, fma(a0, w1, 0.0)))
        else:
            d[6 + 3 * i] = (a0 * 0.0 + a1 * w2) + a2 * -w1
            d[7 + 3 * i] = (a0 * -w2 + a1 * 0.0) + a2 * w0
            d[8 + 3 * i] = (a0 * w1 + a1 * -w0) + a2 * 0.0
    return d


def rk4_step_flat(x: np.ndarray, u: np.ndarray, h: float, c: np.ndarray) -> np.ndarray:
    """`step`'s RK4 and renormalised r_i on flat arrays, R_L NOT yet projected onto SO(3)
    (`project_rotation`; numpy's SVD has no compiled twin): a new (36,) array."""
    f = derivative_flat
    hh = 0.5 * h
    y = np.empty(36)
    k1 = f(x, u, c)
    for i in range(36):
        y[i] = x[i] + hh * k1[i]
    k2 = f(y, u, c)
    for i in range(36):
        y[i] = x[i] + hh * k2[i]
    k3 = f(y, u, c)
    for i in range(36):
        y[i] = x[i] + h * k3[i]
    k4 = f(y, u, c)
    h6, h3 = h / 6.0, h / 3.0
    out = np.empty(36)
    for i in range(36):
        out[i] = (((x[i] + h6 * k1[i]) + h3 * k2[i]) + h3 * k3[i]) + h6 * k4[i]
    for k in range(2):
        r0, r1, r2 = out[30 + 3 * k], out[31 + 3 * k], out[32 + 3 * k]
        nr = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        out[30 + 3 * k], out[31 + 3 * k], out[32 + 3 * k] = r0 / nr, r1 / nr, r2 / nr
    return out


def project_rotation(x: np.ndarray) -> None:
    """R_L of a flat state replaced, in place, by the rotation nearest to it (`step`'s
    projection, numpy's SVD)."""
    x[6:15] = _orthonormalise(x[6:15].reshape(3, 3)).ravel()


@functools.cache
def compiled_rk4() -> Callable[[np.ndarray, np.ndarray, float, np.ndarray], np.ndarray]:
    """The compiled `rk4_step_flat` (x (36,), u (14,), h s, c `plant_constants`) -> (36,).
    Built on first use."""
    return compiled(
        rk4_step_flat,
        derivative_flat=compiled(
            derivative_flat,
            fma=fused_multiply_add(),
            _contact_flat=compiled(_contact_flat),
            _cable_flat=compiled(_cable_flat),
        ),
    )


@functools.cache
def compiled_cable_forces() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The compiled `cable_forces_flat` (x (36,), c `plant_constants`) -> (6,)."""
    return compiled(cable_forces_flat, _cable_flat=compiled(_cable_flat))


def step_flat(x: np.ndarray, u: np.ndarray, h: float, c: np.ndarray) -> np.ndarray:
    """`step` on a flat state and inputs, compiled RK4 then numpy's projection of R_L: the
    same numbers as `step`. Returns a new (36,) array."""
    out = compiled_rk4()(x, u, h, c)
    project_rotation(out)
    return out


@functools.cache
def fused_multiply_add() -> Callable[[float, float, float], float]:
    """`fma` for the compiled kernels: LLVM's llvm.fma.f64, one rounding (`fma` itself when
    numba is missing)."""
    try:  # imported here, as in sitl/model/compiled.py: only the simulators need numba
        from llvmlite import ir  # type: ignore[import-untyped]
        from numba import types
        from numba.extending import intrinsic
    except ImportError:  # pragma: no cover - numba is a dependency
        return fma

    @intrinsic
    def llvm_fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            d = ir.DoubleType()
            fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
            return builder.call(fn, args)

        return sig, codegen

    return llvm_fma  # type: ignore[return-value]
