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

The equations are kernels, written once in sitl/model/elastic_kernels.py; this module holds
the model's data (parameters, state, inputs, their flat layouts, initial states) and the
structured API, thin wrappers over the compiled kernels. Every function broadcasts over
leading batch axes: a state whose fields carry shape (..., 3), (..., 3, 3), (..., 2, 3)
simulates many initial conditions at once (one kernel call loops over the batch). For one
state, `step_flat` is `step` on the 36 flat floats (what the elastic world runs).

Step size (measured with `table1_params()`): airborne, RK4 at dt = 0.01 s keeps the cable
modes (≈ 6.7 rad/s) accurate: energy drift ≈ 2e-9 J/s with taut cables, ≈ 4e-6 J/s when a
cable goes slack and snaps taut (the tension is only C⁰ in its derivative); with ground contact
(k_g = 1e4 N/m, c_g = 200 N s/m, μ = 0.5, ε = 0.01 m/s) use dt ≤ 2e-3 s: the regularised
friction (slope μ F_n/ε) makes RK4 unstable above ≈ 5e-3 s; at 1e-3 and 2e-3 s a sliding
drop comes to rest within 0.2 mm of the same place.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from mocap.geometry import rotation_zyx
from sitl.kernels import bound
from sitl.model import elastic_kernels as kernels
from sitl.model.rk4 import rk4_step

__all__ = [
    "N_FLAT",
    "N_INPUTS",
    "ElasticInputs",
    "ElasticParams",
    "ElasticState",
    "attachment_points",
    "cable_forces",
    "derivative",
    "from_flat",
    "hover_state",
    "inputs_flat",
    "mechanical_energy",
    "on_floor_state",
    "plant_constants",
    "project_rotation",
    "stack_states",
    "step",
    "step_flat",
    "table1_params",
    "to_flat",
]

_E3 = np.array([0.0, 0.0, 1.0])
N_FLAT = kernels.N_STATE
"""Floats in a flat state (`to_flat`)."""
N_INPUTS = kernels.N_INPUTS
"""Floats in flat inputs (`inputs_flat`)."""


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


# --- the flat layouts (sitl/model/elastic_kernels.py) -----------------------------------------
_STATE_FIELDS = (
    ("p_load", (3,)),
    ("v_load", (3,)),
    ("rot_load", (3, 3)),
    ("w_load", (3,)),
    ("p_robots", (2, 3)),
    ("v_robots", (2, 3)),
    ("thrust_dirs", (2, 3)),
)
_INPUT_FIELDS = (
    ("thrust", (2,)),
    ("direction", (2, 3)),
    ("load_force", (3,)),
    ("load_torque", (3,)),
    ("acceleration", (2, 3)),
)


@functools.lru_cache(maxsize=64)
def plant_constants(params: ElasticParams) -> np.ndarray:
    """The kernels' constants, (32,): g, m_L, J_L (3), B_L (3), ^L b_1, ^L b_2, k_i (2),
    l0_i (2), c_i (2), m_Ri (2), d_R, k_θ, ground (1.0 or 0.0), k_g, c_g, μ, ε², vehicle rest
    height, load rest height, 1.0 for double-integrator robots else 0.0 (read-only)."""
    p = params
    c = np.array(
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
            1.0 if p.robot_model == "double_integrator" else 0.0,
        ],
        dtype=float,
    )
    c.flags.writeable = False
    return c


def _flat(
    record: Any, layout: tuple[tuple[str, tuple[int, ...]], ...], batch: tuple[int, ...]
) -> np.ndarray:
    """The fields of `record` broadcast to `batch` and laid out flat: (prod(batch), n)."""
    rows = int(np.prod(batch, dtype=int))
    parts = [
        np.broadcast_to(np.asarray(getattr(record, name), dtype=float), batch + tail).reshape(
            rows, -1
        )
        for name, tail in layout
    ]
    return np.ascontiguousarray(np.concatenate(parts, axis=-1))


def _batch_shape(state: ElasticState, *more: Any) -> tuple[int, ...]:
    shapes = [
        np.shape(getattr(state, n))[: np.ndim(getattr(state, n)) - len(t)] for n, t in _STATE_FIELDS
    ]
    for record in more:
        shapes += [
            np.shape(getattr(record, n))[: np.ndim(getattr(record, n)) - len(t)]
            for n, t in _INPUT_FIELDS
        ]
    return tuple(np.broadcast_shapes(*shapes))


def _state_of(x: np.ndarray, batch: tuple[int, ...]) -> ElasticState:
    """The batched state of flat rows x (prod(batch), 36) (views of x)."""
    out, k = {}, 0
    for name, tail in _STATE_FIELDS:
        n = int(np.prod(tail))
        out[name] = x[:, k : k + n].reshape(batch + tail)
        k += n
    return ElasticState(**out)


def to_flat(state: ElasticState) -> np.ndarray:
    """An unbatched state as its 36 floats: p_L, v_L, R_L (row-major), ω_L, p_R1, p_R2,
    v_R1, v_R2, r_1, r_2."""
    return _flat(state, _STATE_FIELDS, ())[0]


def from_flat(x: np.ndarray) -> ElasticState:
    """The state of 36 floats (copies)."""
    return _state_of(np.array(x[:N_FLAT], dtype=float).reshape(1, N_FLAT), ())


def inputs_flat(inputs: ElasticInputs) -> np.ndarray:
    """Unbatched inputs as 20 floats: T_1, T_2, r_d1, r_d2, load force, load torque, u_R1,
    u_R2."""
    return _flat(inputs, _INPUT_FIELDS, ())[0]


# --- the structured API: wrappers over the compiled kernels ------------------------------------
def attachment_points(state: ElasticState, params: ElasticParams) -> np.ndarray:
    """b_i = p_L + R_L ^L b_i, (..., 2, 3), world (T Section II)."""
    batch = _batch_shape(state)
    x = _flat(state, _STATE_FIELDS, batch)
    return kernels.batch_kernels().cables(x, plant_constants(params))[:, 6:].reshape((*batch, 2, 3))


def cable_forces(state: ElasticState, params: ElasticParams) -> np.ndarray:
    """f_i of (1), (..., 2, 3), N, world: the force of cable i on the load at B_i."""
    batch = _batch_shape(state)
    x = _flat(state, _STATE_FIELDS, batch)
    return kernels.batch_kernels().cables(x, plant_constants(params))[:, :6].reshape((*batch, 2, 3))


def derivative(
    t: float, state: ElasticState, inputs: ElasticInputs, params: ElasticParams
) -> ElasticState:
    """Time derivative of the state (T (1)-(2), P&D (36), ground contact); the returned
    record's fields hold p_L', v_L', R_L' (= R_L S(ω_L)), ω_L', p_R', v_R', r_i'. The field
    is autonomous: t is not used."""
    batch = _batch_shape(state, inputs)
    x = _flat(state, _STATE_FIELDS, batch)
    u = _flat(inputs, _INPUT_FIELDS, batch)
    return _state_of(kernels.batch_kernels().derivatives(x, u, plant_constants(params)), batch)


def _orthonormalise(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to R (polar factor via SVD)."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def step(
    state: ElasticState, inputs: InputsLike, dt: float, params: ElasticParams, t: float = 0.0
) -> ElasticState:
    """One classical RK4 step of length dt (s), then R_L projected back onto SO(3) and r_i
    renormalised. `inputs` is either held over the step or a function (t, state) -> inputs
    evaluated at every stage (for a continuous closed loop such as T (4)): then the same
    RK4 (sitl/model/rk4.py) runs uncompiled over the batch with the compiled vector field."""
    c = plant_constants(params)
    if callable(inputs):
        batch = _batch_shape(state)
        field_of = kernels.batch_kernels().derivatives

        def closed_loop(x: np.ndarray, tt: float, c: np.ndarray) -> np.ndarray:
            u = _flat(inputs(tt, _state_of(x, batch)), _INPUT_FIELDS, batch)
            return field_of(x, u, c)

        x = _flat(state, _STATE_FIELDS, batch)
        y = bound(rk4_step, derivative=closed_loop)(x, t, t + 0.5 * dt, t + dt, dt, c)
        kernels.batch_kernels().normalise(y)
    else:
        batch = _batch_shape(state, inputs)
        x = _flat(state, _STATE_FIELDS, batch)
        y = kernels.batch_kernels().steps(x, _flat(inputs, _INPUT_FIELDS, batch), dt, c)
    rows = y.shape[0]
    y[:, 6:15] = _orthonormalise(y[:, 6:15].reshape(rows, 3, 3)).reshape(rows, 9)
    return _state_of(y, batch)


def project_rotation(x: np.ndarray) -> None:
    """R_L of a flat state replaced, in place, by the rotation nearest to it (`step`'s
    projection, numpy's SVD)."""
    x[6:15] = _orthonormalise(x[6:15].reshape(3, 3)).ravel()


def step_flat(x: np.ndarray, u: np.ndarray, h: float, c: np.ndarray) -> np.ndarray:
    """`step` on one flat state and inputs held over the step (compiled RK4, then numpy's
    projection of R_L). Returns a new (36,) array."""
    out = kernels.compiled_step()(x, u, u, u, h, c)
    project_rotation(out)
    return out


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
