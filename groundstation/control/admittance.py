"""Tognon et al.'s master-slave admittance law with internal force (T (3), (6)-(8), (19)).

Each robot runs the admittance filter (3)

    M_Ai p_Ri'' = -B_Ai p_Ri' - K_Ai p_Ri - f_i + π_Ai,

robot 1 the master (K_A1 ≠ 0), robot 2 the slave (K_A2 = 0). The forcing input π_A of
Theorem 1 makes the desired load pose (p̄_L, R̄_L) an equilibrium with internal force t_L:

    f̄ = (m_L g / 2) [e3; e3] + t_L [R̄_L e1; -R̄_L e1]                        (8)
    p̄_Ri = p̄_L + R̄_L ^L b_i + (|f̄_i|/k_i + l0_i) f̄_i/|f̄_i|                 (7)
    π̄_A = K_A p̄_R + f̄                                                        (6)

(errata: the f_i in (7) are the f̄_i). Only R̄_L e1, the load axis, enters (^L b_1 = -^L b_2 =
|^L b_1| e1, Assumption 1), so a `Setpoint` (p̄_L, n̄ = R̄_L e1) is the whole desired pose; its
n̄ may be tilted (Table I pitches the load by π/8). When the set-point changes, π_A moves
from the old π̄_A to the new one along a quintic in time (19) over `transport_time`.

Cable force: the law needs f_i, the force of cable i on the load (the robot feels -f_i).
On real hardware there is no force sensor: it is computed from the mocap poses and the cable
model (1), f_i = k_i max(|p_Ri - b_i| - l0_i, 0) (p_Ri - b_i)/|p_Ri - b_i| with
b_i = p_L ± |^L b_1| n, i.e. k_i times the measured stretch (`measured_cable_forces`).

From filter to vehicle: the paper assumes a position-controlled robot that follows the
filter exactly (p_R'' = u_R, a double integrator that does not feel the cable). Our vehicles
are thrust-vectoring point masses with a first-order attitude loop, pulled by -f_i. The
filter therefore runs here as a reference model (state p_ref, v_ref, integrated with the
measured f_i), and the law returns the world-frame force

    u_i = m_Ri (a_ref + g e3) + f_i + m_Ri (k_p (p_ref - p_Ri) + k_d (v_ref - v_Ri)),

the filter acceleration plus weight, the cable's pull cancelled with the measured f_i and a
tracking PD: with perfect tracking the vehicle is the paper's double integrator.

The equations (1), (3), (19) and the tick are kernels (sitl/kernels.py): `admittance_tick` is
the law's step, and `measured_cable_forces`, `admittance_acceleration` and
`AdmittanceLaw.forcing` are thin wrappers over the same compiled scalar code; (6)-(8) are
numpy (evaluated once per set-point).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.signals import ControlOutput, Setpoint, SystemState
from sitl.kernels import compiled, freeze

if TYPE_CHECKING:  # pragma: no cover
    from groundstation.config import Config

__all__ = [
    "AdmittanceController",
    "AdmittanceLaw",
    "AdmittanceParams",
    "AdmittanceState",
    "accelerations_kernel",
    "admittance_acceleration",
    "admittance_params",
    "admittance_tick",
    "build_admittance_controller",
    "cable_forces_kernel",
    "compiled_accelerations",
    "compiled_cable_forces",
    "compiled_forcing",
    "compiled_tick",
    "equilibrium_forces",
    "equilibrium_robot_positions",
    "forcing_input",
    "forcing_kernel",
    "law_constants",
    "measured_cable_forces",
    "table1_law",
    "transport_profile",
]

_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class AdmittanceParams:
    """The law's gains and its model of the system (T Table I).

    virtual_mass, virtual_damping, virtual_stiffness: ((3,), (3,)) the diagonals of M_Ai,
    B_Ai, K_Ai (kg, N s/m, N/m); robot 1 is the master, K_A2 must be 0.
    internal_force: t_L, N (> 0 for a stable desired pose, Theorem 3).
    gravity: m/s².  load_mass: m_L, kg.  half_length: |^L b_1|, m.  stiffness: k_i, N/m.
    rest_lengths: l0_i, m.  robot_masses: m_Ri, kg (force conversion only).
    transport_time: t_f of (19), s.  tracking_kp: 1/s², tracking_kd: 1/s, the PD that makes
    the vehicle follow the filter.
    """

    virtual_mass: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (3.0, 3.0, 3.0),
        (0.5, 0.5, 0.5),
    )
    virtual_damping: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (18.0, 18.0, 18.0),
        (1.3, 1.3, 1.3),
    )
    virtual_stiffness: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (15.0, 15.0, 15.0),
        (0.0, 0.0, 0.0),
    )
    internal_force: float = 1.5
    gravity: float = 9.81
    load_mass: float = 0.9
    half_length: float = 0.433
    stiffness: tuple[float, float] = (20.0, 20.0)
    rest_lengths: tuple[float, float] = (1.0, 1.0)
    robot_masses: tuple[float, float] = (1.02, 0.993)
    transport_time: float = 10.0
    tracking_kp: float = 16.0
    tracking_kd: float = 8.0

    def __post_init__(self) -> None:
        if any(v != 0.0 for v in self.virtual_stiffness[1]):
            raise ValueError("virtual_stiffness: the slave's K_A2 must be 0 (T Section III)")
        if not all(v > 0.0 for v in self.virtual_stiffness[0]):
            raise ValueError("virtual_stiffness: the master's K_A1 must be positive")
        if self.transport_time <= 0.0:
            raise ValueError("transport_time: must be positive")


def table1_law(**changes: Any) -> AdmittanceParams:
    """The controller gains of T Table I (the defaults), with `changes` applied."""
    return replace(AdmittanceParams(), **changes)


def _signs() -> np.ndarray:
    return np.array([[1.0], [-1.0]])


def equilibrium_forces(params: AdmittanceParams, axis: np.ndarray, t_L: float) -> np.ndarray:
    """f̄ of (8), (2, 3) N: the cable forces on the load that hold it at axis n̄ = R̄_L e1 with
    internal force t_L."""
    n = np.asarray(axis, dtype=float)
    return 0.5 * params.load_mass * params.gravity * _E3 + t_L * _signs() * n


def equilibrium_robot_positions(
    params: AdmittanceParams, position: np.ndarray, axis: np.ndarray, t_L: float
) -> np.ndarray:
    """p̄_R of (7), (2, 3) m: where the robots stand when the load is at (p̄_L, n̄)."""
    f = equilibrium_forces(params, axis, t_L)
    tension = np.linalg.norm(f, axis=-1)
    if np.any(tension < 1e-9):
        raise ValueError("equilibrium_robot_positions: a cable force f̄_i is 0, (7) is singular")
    b = np.asarray(position, dtype=float) + params.half_length * _signs() * np.asarray(axis)
    length = tension / np.asarray(params.stiffness) + np.asarray(params.rest_lengths)
    return b + (length / tension)[:, None] * f


def forcing_input(
    params: AdmittanceParams, position: np.ndarray, axis: np.ndarray, t_L: float
) -> np.ndarray:
    """π̄_A of (6), (2, 3): K_A p̄_R + f̄."""
    K = np.asarray(params.virtual_stiffness)
    return K * equilibrium_robot_positions(params, position, axis, t_L) + equilibrium_forces(
        params, axis, t_L
    )


def measured_cable_forces(
    params: AdmittanceParams, load_position: np.ndarray, load_axis: np.ndarray, p_R: np.ndarray
) -> np.ndarray:
    """f_i of (1) from mocap poses, (..., 2, 3) N: k_i times the measured stretch of
    |p_Ri - b_i| along the cable, b_i = p_L ± |^L b_1| n (0 while slack)."""
    arrays = (
        np.asarray(load_position, dtype=float)[..., None, :],
        np.asarray(load_axis, dtype=float)[..., None, :],
        np.asarray(p_R, dtype=float),
    )
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    p_L, n, p = (np.broadcast_to(a, shape).reshape(-1, 2, 3) for a in arrays)
    rows = (np.ascontiguousarray(p_L[:, 0]), np.ascontiguousarray(n[:, 0]), np.ascontiguousarray(p))
    return compiled_cable_forces()(*rows, law_constants(params)).reshape(shape)


def admittance_acceleration(
    params: AdmittanceParams, p_R: np.ndarray, v_R: np.ndarray, f: np.ndarray, pi: np.ndarray
) -> np.ndarray:
    """u_R of (3), (..., 2, 3) m/s²: M_A⁻¹ (-B_A v_R - K_A p_R - f + π_A)."""
    arrays = [np.asarray(a, dtype=float) for a in (p_R, v_R, f, pi)]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    rows = [np.ascontiguousarray(np.broadcast_to(a, shape).reshape(-1, 2, 3)) for a in arrays]
    return compiled_accelerations()(*rows, law_constants(params)).reshape(shape)


def transport_profile(s: float) -> float:
    """The smooth blend of (19): 0 at s <= 0, 1 at s >= 1, 10s³ - 15s⁴ + 6s⁵ between (zero
    velocity and acceleration at both ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


@functools.lru_cache(maxsize=32)
def law_constants(params: AdmittanceParams) -> np.ndarray:
    """The kernels' constants, (29,), in the order they unpack them: g, k_p, k_d, then per
    robot i: ±|^L b_1|, k_i, l0_i, m_Ri, -B_Ai (3), K_Ai (3), M_Ai (3) (read-only)."""
    p = params
    c = [p.gravity, p.tracking_kp, p.tracking_kd]
    for i, sign in ((0, 1.0), (1, -1.0)):
        c += [p.half_length * sign, p.stiffness[i], p.rest_lengths[i], p.robot_masses[i]]
        c += [-float(b) for b in p.virtual_damping[i]]
        c += [*p.virtual_stiffness[i], *p.virtual_mass[i]]
    out = np.array(c, dtype=float)
    out.flags.writeable = False
    return out


def _cable_force(
    p_L: np.ndarray, n: np.ndarray, p_Ri: np.ndarray, c: np.ndarray, i: int
) -> tuple[float, float, float]:
    """f_i = k_i max(|l_i| - l0_i, 0) l_i/|l_i|, l_i = p_Ri - (p_L ± |^L b_1| n)   (1)"""
    hs, k, l0, _ = c[3 + 13 * i : 7 + 13 * i]
    e0 = p_Ri[0] - (p_L[0] + hs * n[0])
    e1 = p_Ri[1] - (p_L[1] + hs * n[1])
    e2 = p_Ri[2] - (p_L[2] + hs * n[2])
    length = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    stretch = length - l0
    q = k * (0.0 if stretch < 0.0 else stretch) / (1e-12 if length < 1e-12 else length)
    return q * e0, q * e1, q * e2


def _filter_acceleration(
    pr: float, vr: float, f: float, pi: float, c: np.ndarray, i: int, j: int
) -> float:
    """Axis j of robot i's u_R of (3): (-B v_R - K p_R - f + π) / M."""
    o = 3 + 13 * i
    minus_b, k, m = c[o + 4 + j], c[o + 7 + j], c[o + 10 + j]
    return (((minus_b * vr - k * pr) - f) + pi) / m


def _blend(pi_from: float, pi_to: float, blend: float) -> float:
    """π_A of (19) at `blend` (`transport_profile`) between the transport's ends."""
    return pi_from + blend * (pi_to - pi_from)


def admittance_tick(
    p_L: np.ndarray,
    n: np.ndarray,
    p_R: np.ndarray,
    v_R: np.ndarray,
    p_ref: np.ndarray,
    v_ref: np.ndarray,
    pi_from: np.ndarray,
    pi_to: np.ndarray,
    c: np.ndarray,
    blend: float,
    dt: float,
) -> np.ndarray:
    """One step of `AdmittanceLaw`: the cable forces f_i of (1) from the measured poses, π_A
    of (19) at `blend`, the filter (3) advanced by semi-implicit Euler, the vehicles' forces.
    p_L, n: (3,); p_R, v_R, p_ref, v_ref, pi_from, pi_to: (2, 3); c: `law_constants`.
    Returns (30,): force, p_R - p_ref, v_R - v_ref, the next p_ref and v_ref, each (2, 3)
    row-major."""
    out = np.empty(30)
    g, kp, kd = c[0], c[1], c[2]
    for i in range(2):
        m = c[6 + 13 * i]
        f = _cable_force(p_L, n, p_R[i], c, i)
        for j in range(3):
            pi = _blend(pi_from[i, j], pi_to[i, j], blend)
            pr, vr = p_ref[i, j], v_ref[i, j]
            a = _filter_acceleration(pr, vr, f[j], pi, c, i, j)
            vn = vr + dt * a
            ep, ev = p_R[i, j] - pr, v_R[i, j] - vr
            gz = g * (1.0 if j == 2 else 0.0)  # g e3
            out[3 * i + j] = (m * (a + gz) + f[j]) - m * (kp * ep + kd * ev)
            out[6 + 3 * i + j] = ep
            out[12 + 3 * i + j] = ev
            out[18 + 3 * i + j] = pr + dt * vn
            out[24 + 3 * i + j] = vn
    return out


def cable_forces_kernel(
    p_L: np.ndarray, n: np.ndarray, p_R: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """`_cable_force` of every row: p_L, n (B, 3), p_R (B, 2, 3) -> (B, 2, 3)."""
    out = np.empty(p_R.shape)
    for b in range(p_R.shape[0]):
        for i in range(2):
            out[b, i, 0], out[b, i, 1], out[b, i, 2] = _cable_force(p_L[b], n[b], p_R[b, i], c, i)
    return out


def accelerations_kernel(
    p_R: np.ndarray, v_R: np.ndarray, f: np.ndarray, pi: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """`_filter_acceleration` of every row: each (B, 2, 3) -> (B, 2, 3)."""
    out = np.empty(p_R.shape)
    for b in range(p_R.shape[0]):
        for i in range(2):
            for j in range(3):
                out[b, i, j] = _filter_acceleration(
                    p_R[b, i, j], v_R[b, i, j], f[b, i, j], pi[b, i, j], c, i, j
                )
    return out


def forcing_kernel(pi_from: np.ndarray, pi_to: np.ndarray, blend: float) -> np.ndarray:
    """`_blend` of every entry: (2, 3) -> (2, 3)."""
    out = np.empty((2, 3))
    for i in range(2):
        for j in range(3):
            out[i, j] = _blend(pi_from[i, j], pi_to[i, j], blend)
    return out


@functools.cache
def _compiled_parts() -> tuple[Callable[..., Any], ...]:
    return compiled(_cable_force), compiled(_filter_acceleration), compiled(_blend)


@functools.cache
def compiled_tick() -> Callable[..., np.ndarray]:
    """The compiled `admittance_tick`, frozen on the loop's argument types."""
    force, accel, blend = _compiled_parts()
    kernel = compiled(admittance_tick, _cable_force=force, _filter_acceleration=accel, _blend=blend)
    v3, v23 = np.ones(3), np.ones((2, 3))
    return freeze(kernel, v3, v3, v23, v23, v23, v23, v23, v23, np.ones(29), 0.5, 0.01, outputs=0)


@functools.cache
def compiled_cable_forces() -> Callable[..., np.ndarray]:
    """The compiled `cable_forces_kernel`."""
    return compiled(cable_forces_kernel, _cable_force=_compiled_parts()[0])


@functools.cache
def compiled_accelerations() -> Callable[..., np.ndarray]:
    """The compiled `accelerations_kernel`."""
    return compiled(accelerations_kernel, _filter_acceleration=_compiled_parts()[1])


@functools.cache
def compiled_forcing() -> Callable[..., np.ndarray]:
    """The compiled `forcing_kernel`, frozen (a new set-point runs it in flight)."""
    kernel = compiled(forcing_kernel, _blend=_compiled_parts()[2])
    return freeze(kernel, np.ones((2, 3)), np.ones((2, 3)), 0.5, outputs=0)


@dataclass(frozen=True)
class AdmittanceState:
    """The law's memory.

    t: s, time of the last step.  p_ref, v_ref: (2, 3) the filter state (the virtual robots).
    pi_from, pi_to: (2, 3) the forcing input at the start and end of the current transport
    (19); blend_start: s, when it started.  target_p, target_n: the set-point π_to is for.
    """

    t: float
    p_ref: np.ndarray
    v_ref: np.ndarray
    pi_from: np.ndarray
    pi_to: np.ndarray
    blend_start: float
    target_p: np.ndarray
    target_n: np.ndarray


class AdmittanceLaw:
    """The law (3) with forcing input (6)-(8) and transport (19); same call shape as the PID
    law: `initial_state(x, sp)` then `step(state, x, sp, dt) -> (state, ControlOutput)`.

    `step` runs the compiled `admittance_tick`."""

    def __init__(self, params: AdmittanceParams) -> None:
        self.params = params
        self._c = law_constants(params)
        self._tick = compiled_tick()
        self._forcing = compiled_forcing()

    def forcing(self, state: AdmittanceState, t: float) -> np.ndarray:
        """π_A(t) of (19), (2, 3)."""
        s = transport_profile((t - state.blend_start) / self.params.transport_time)
        return self._forcing(state.pi_from, state.pi_to, s)

    def initial_state(
        self, x: SystemState, sp: Setpoint, from_rest: bool = False
    ) -> AdmittanceState:
        """Filter started at the vehicles' measured state, π_A at the set-point's π̄_A (no
        transport at start); `from_rest`: π_A starts at K_A p_R + f, the input of (3) that
        holds the vehicles at rest where they stand with their measured cable forces (0 for
        slack cables on the floor), and (19) carries it to π̄_A over `transport_time` (the
        lift-off: the slave's pull, hence each cable's tension, grows with the blend)."""
        pi = forcing_input(self.params, sp.p, sp.n, self.params.internal_force)
        start = pi
        if from_rest:
            f = measured_cable_forces(self.params, x.p, x.n, x.p_uav)
            start = np.asarray(self.params.virtual_stiffness) * np.asarray(x.p_uav) + f
        return AdmittanceState(
            t=x.t,
            p_ref=np.array(x.p_uav, dtype=float),
            v_ref=np.array(x.v_uav, dtype=float),
            pi_from=start,
            pi_to=pi,
            blend_start=x.t,
            target_p=np.array(sp.p, dtype=float),
            target_n=np.array(sp.n, dtype=float),
        )

    def step(
        self, state: AdmittanceState, x: SystemState, sp: Setpoint, dt: float
    ) -> tuple[AdmittanceState, ControlOutput]:
        """Advance the filter by dt (s, semi-implicit Euler with f_i held) and return the
        vehicles' forces (N, world). A new held set-point (no rate: `sp.v` None) starts a
        transport (19) from the current π_A; a moving one (with a rate: the supervisor's
        descent or follow, already smooth) sets π_A = π̄_A of it at once, as (19) would
        restart every tick and barely move π_A."""
        prm = self.params
        sp_p, sp_n = np.asarray(sp.p).tolist(), np.asarray(sp.n).tolist()
        if sp_p != state.target_p.tolist() or sp_n != state.target_n.tolist():  # a new target
            target = forcing_input(prm, sp.p, sp.n, prm.internal_force)
            state = replace(
                state,
                pi_from=self.forcing(state, x.t) if sp.v is None else target,
                pi_to=target,
                blend_start=x.t,
                target_p=np.array(sp.p, dtype=float),
                target_n=np.array(sp.n, dtype=float),
            )
        t = x.t
        blend = transport_profile((t - state.blend_start) / prm.transport_time)
        out5 = self._tick(  # arrays of another kind: `sitl.kernels.FrozenKernel`'s rule
            x.p,
            x.n,
            x.p_uav,
            x.v_uav,
            state.p_ref,
            state.v_ref,
            state.pi_from,
            state.pi_to,
            self._c,
            blend,
            dt,
        ).reshape(5, 2, 3)  # force, e_p, e_v, p_ref, v_ref
        out = ControlOutput(
            t=t,
            force=out5[0],
            integral=np.zeros(2),
            position_error=out5[1],
            velocity_error=out5[2],
        )
        new = AdmittanceState(
            t,
            out5[3],
            out5[4],
            state.pi_from,
            state.pi_to,
            state.blend_start,
            state.target_p,
            state.target_n,
        )
        return new, out


def admittance_params(config: Config) -> AdmittanceParams:
    """The law of a config: gains from `controller.admittance` (scalar M_A, B_A, K_A per
    robot times I), the model from `controller.bar_mass` (m_L), `system.attachments`
    (|^L b_1|, d_1 = -d_2 > 0), `system.cable_lengths` (l0_i), `system.vehicle_masses`
    (m_Ri) and `controller.admittance.cable_stiffness` (k_i)."""
    a, s = config.controller.admittance, config.system
    d1, d2 = s.attachments
    if d1 <= 0.0 or abs(d1 + d2) > 1e-9:
        raise ValueError(
            f"system.attachments: the admittance law needs d_1 = -d_2 > 0 (Assumption 1), "
            f"got {d1}, {d2}"
        )
    if config.controller.bar_mass <= 0.0:
        raise ValueError("controller.bar_mass: the admittance law needs the load mass m_L > 0")

    def diag(
        v: tuple[float, float],
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        a, b = (float(x) for x in v)
        return ((a, a, a), (b, b, b))

    return AdmittanceParams(
        virtual_mass=diag(a.inertia),
        virtual_damping=diag(a.damping),
        virtual_stiffness=diag(a.stiffness),
        internal_force=a.internal_force,
        gravity=s.gravity,
        load_mass=config.controller.bar_mass,
        half_length=float(d1),
        stiffness=a.cable_stiffness,
        rest_lengths=s.cable_lengths,
        robot_masses=s.vehicle_masses,
        transport_time=a.transport_time,
        tracking_kp=a.tracking_kp,
        tracking_kd=a.tracking_kd,
    )


class AdmittanceController:
    """`AdmittanceLaw` in the loop's controller protocol (groundstation/loop.py): the law's
    state starts at the first valid estimate (filter at the vehicles' measured state, π_A at
    that tick's set-point). `integrate` is ignored (the law has no integral); a supervisor's
    hold set-point starts a transport (19) like any new set-point."""

    def __init__(self, law: AdmittanceLaw, setpoints: Any = None, from_rest: bool = False) -> None:
        self.law = law
        self.setpoints = setpoints
        self.from_rest = from_rest  # the flight's lift-off (`AdmittanceLaw.initial_state`)

    def initial_state(self) -> AdmittanceState | None:
        return None

    def step(
        self,
        state: AdmittanceState | None,
        x: SystemState,
        sp: Setpoint,
        dt: float,
        integrate: bool = True,
    ) -> tuple[AdmittanceState, ControlOutput]:
        if state is None:
            state = self.law.initial_state(x, sp, self.from_rest)
        return self.law.step(state, x, sp, dt)


def build_admittance_controller(config: Config, setpoints: Any = None) -> AdmittanceController:
    """The loop's controller for ``controller.type: admittance`` (groundstation/pipeline.py).
    `setpoints` should hold each mission target (no blending): the law moves π_A by (19).
    ``controller.admittance.start: rest`` starts π_A where the vehicles stand (fly)."""
    law = AdmittanceLaw(admittance_params(config))
    return AdmittanceController(law, setpoints, config.controller.admittance.start == "rest")
