"""Equilibria, stability and storage function of the admittance law on the elastic plant
(T Theorems 2-4, (8), (10)-(18)), and a simulator of the paper's closed loop (4).

Read with docs/errata.md: the equilibrium condition of Theorem 2 is t_L (R_L e1 × R̄_L e1) = 0,
so for t_L ≠ 0 the load axis is ±R̄_L e1: the desired pose (R_L = R̄_L Rx(φ), p_L = p̄_L),
or the mirrored one (R_L = R̄_L Rz(π) Rx(φ), p_L = p̄_L + 2 R̄_L ^L b_1: reflected through
B_1, the axis reversed). Theorem 3: for t_L > 0 the desired set is asymptotically stable and
the mirrored one unstable; for t_L < 0 the other way round; for t_L = 0 every R_L is an
equilibrium (Remark 3) and only the whole set is asymptotically stable.
The roll φ about the load axis is never controlled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.config import load_mission
from groundstation.control.admittance import (
    AdmittanceParams,
    admittance_acceleration,
    admittance_params,
    equilibrium_forces,
    equilibrium_robot_positions,
    forcing_input,
    transport_profile,
)
from mocap.geometry import rotation_zyx, zyx_pitch_yaw
from sitl.model.elastic import (
    ElasticInputs,
    ElasticParams,
    ElasticState,
    attachment_points,
    cable_forces,
    derivative,
    step,
)
from sitl.model.params import elastic_params

__all__ = [
    "ClosedLoopRun",
    "Equilibrium",
    "LoadPose",
    "StorageTerms",
    "admittance_check_report",
    "closed_loop_inputs",
    "equilibria",
    "equilibrium_state",
    "linearised_eigenvalues",
    "pose_of_axis",
    "simulate_closed_loop",
    "storage_function",
    "storage_terms",
]

if TYPE_CHECKING:  # pragma: no cover
    from groundstation.config import Config, Mission

_E3 = np.array([0.0, 0.0, 1.0])
_RZ_PI = np.diag([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class LoadPose:
    """A load pose: position (3,) m, world; rotation (3, 3) load to world."""

    position: np.ndarray
    rotation: np.ndarray

    @staticmethod
    def from_euler(position: np.ndarray, roll: float, pitch: float, yaw: float) -> LoadPose:
        """The pose with ZYX Euler angles (rad), as Table I gives the desired pose."""
        return LoadPose(np.asarray(position, dtype=float), rotation_zyx(roll, pitch, yaw))

    @property
    def axis(self) -> np.ndarray:
        """R e1, the load axis (the direction from B_2 to B_1)."""
        return self.rotation[:, 0]


@dataclass(frozen=True)
class Equilibrium:
    """One equilibrium of Theorem 2 (representative roll φ = 0).

    kind: ``"desired"`` (set Q⁺) or ``"mirrored"`` (set Q⁻).  pose: the load pose.
    robot_positions: (2, 3) p_R of (14), m.  forces: (2, 3) the cable forces on the load
    there (= f̄ of (8)).
    stable: the system returns to this pose from nearby states (Theorem 3; False for
    t_L = 0, where the pose is only one point of a continuum).  reason: why, in words.
    """

    kind: str
    pose: LoadPose
    robot_positions: np.ndarray
    forces: np.ndarray
    stable: bool
    reason: str


def equilibria(params: AdmittanceParams, desired: LoadPose, t_L: float) -> list[Equilibrium]:
    """The equilibria of Theorem 2 (14) for π_A = π̄_A(q̄_L, t_L), with their stability per
    Theorem 3: [desired, mirrored]."""
    f = equilibrium_forces(params, desired.axis, t_L)
    p_R = equilibrium_robot_positions(params, desired.position, desired.axis, t_L)
    b1 = params.half_length * desired.axis
    mirror_R = desired.rotation @ _RZ_PI
    mirror_p = desired.position + 2.0 * b1
    # (14): p_R1 = p̄_R1; p_R2 = b_2 + (|f̄_2|/k_2 + l0_2) f̄_2/|f̄_2| with b_2 = p̄_L + 3 R̄ ^L b_1
    t2 = np.linalg.norm(f[1])
    mirror_R2 = mirror_p + b1 + (t2 / params.stiffness[1] + params.rest_lengths[1]) * f[1] / t2
    mirror_pR = np.stack((p_R[0], mirror_R2))
    if t_L > 0.0:
        st = (True, False)
        why = (
            f"t_L = {t_L:g} N > 0: X⁺ is locally asymptotically stable (Theorem 3, LaSalle)",
            f"t_L = {t_L:g} N > 0: X⁻ is unstable (Theorem 3); V there exceeds V at the "
            f"desired pose by 4|^L b_1| t_L = {4 * params.half_length * t_L:.3g} J",
        )
    elif t_L < 0.0:
        st = (False, True)
        why = (
            f"t_L = {t_L:g} N < 0: X⁺ is unstable (Theorem 3, Chetaev): the load turns over",
            f"t_L = {t_L:g} N < 0: X⁻ is locally asymptotically stable (Theorem 3)",
        )
    else:
        st = (False, False)
        msg = (
            "t_L = 0: every load attitude is an equilibrium (Remark 3); the continuum X(0) is "
            "asymptotically stable as a set, the final attitude depends on the initial state"
        )
        why = (msg, msg)
    return [
        Equilibrium("desired", desired, p_R, f, st[0], why[0]),
        Equilibrium("mirrored", LoadPose(mirror_p, mirror_R), mirror_pR, f, st[1], why[1]),
    ]


def equilibrium_state(eq: Equilibrium) -> ElasticState:
    """The zero-velocity plant state of an equilibrium (thrust directions vertical)."""
    return ElasticState(
        np.array(eq.pose.position, dtype=float),
        np.zeros(3),
        np.array(eq.pose.rotation, dtype=float),
        np.zeros(3),
        np.array(eq.robot_positions, dtype=float),
        np.zeros((2, 3)),
        np.tile(_E3, (2, 1)),
    )


def closed_loop_inputs(
    law: AdmittanceParams, plant: ElasticParams, pi: np.ndarray | Callable[[float], np.ndarray]
) -> Callable[[float, ElasticState], ElasticInputs]:
    """The paper's closed loop (4) as a plant input function (t, state) -> inputs: each
    double-integrator robot accelerates with u_R of (3), using the plant's true f_i and the
    forcing input `pi` ((2, 3), or a function of t returning it)."""

    def inputs(t: float, x: ElasticState) -> ElasticInputs:
        p = pi(t) if callable(pi) else pi
        a = admittance_acceleration(law, x.p_robots, x.v_robots, cable_forces(x, plant), p)
        return ElasticInputs(acceleration=a)

    return inputs


@dataclass(frozen=True)
class StorageTerms:
    """The terms of V (18) the desired pose fixes: f̄ (2, 3) of (8), p̄_R (2, 3) of (7), and
    V_0 = Σ (½|f̄_i|²/k_i + l0_i |f̄_i|), J."""

    f_bar: np.ndarray
    p_bar: np.ndarray
    v0: float


def storage_terms(
    plant: ElasticParams, law: AdmittanceParams, desired: LoadPose, t_L: float
) -> StorageTerms:
    """`StorageTerms` of V w.r.t. `desired` with internal force t_L (once per set-point)."""
    f_bar = equilibrium_forces(law, desired.axis, t_L)
    p_bar = equilibrium_robot_positions(law, desired.position, desired.axis, t_L)
    k = np.asarray(plant.stiffness)
    l0 = np.asarray(plant.rest_lengths)
    tb = np.linalg.norm(f_bar, axis=-1)
    return StorageTerms(f_bar, p_bar, float(np.sum(0.5 * tb**2 / k + l0 * tb)))


def storage_function(
    x: ElasticState,
    plant: ElasticParams,
    law: AdmittanceParams,
    desired: LoadPose,
    t_L: float,
    terms: StorageTerms | None = None,
) -> np.ndarray:
    """V of (18) with the errata's factor 2|^L b_1| on the attitude term, (...,) J:

    V = ½(v_Rᵀ M_A v_R + e_Rᵀ K_A e_R + v_Lᵀ M_L v_L + Σ k_i (|l_i| - l0_i)₊²)
        - Σ l_iᵀ f̄_i + 2|^L b_1| t_L (1 - (R̄_L e1)ᵀ R_L e1) + V_0,

    e_R = p̄_R - p_R; V_0 = Σ (½|f̄_i|²/k_i + l0_i |f̄_i|) makes V(x̄) = 0. Along the closed
    loop (4) with constant π̄_A, V' = -v_Rᵀ B_A v_R - ω_Lᵀ B_L ω_L (Theorem 3).
    `terms`: `storage_terms(plant, law, desired, t_L)` when already at hand."""
    if terms is None:
        terms = storage_terms(plant, law, desired, t_L)
    f_bar, p_bar = terms.f_bar, terms.p_bar
    M = np.asarray(law.virtual_mass)
    K = np.asarray(law.virtual_stiffness)
    e_R = p_bar - x.p_robots
    v = 0.5 * np.sum(M * x.v_robots**2 + K * e_R**2, axis=(-2, -1))
    v = v + 0.5 * plant.load_mass * np.sum(x.v_load**2, axis=-1)
    v = v + 0.5 * np.sum(np.asarray(plant.load_inertia) * x.w_load**2, axis=-1)
    ell = x.p_robots - attachment_points(x, plant)
    k = np.asarray(plant.stiffness)
    l0 = np.asarray(plant.rest_lengths)
    stretch = np.maximum(np.linalg.norm(ell, axis=-1) - l0, 0.0)
    v = v + 0.5 * np.sum(k * stretch**2, axis=-1)
    v = v - np.sum(ell * f_bar, axis=(-2, -1))
    axis = x.rot_load[..., :, 0]
    v = v + 2.0 * law.half_length * t_L * (1.0 - axis @ desired.axis)
    return v + terms.v0


def pose_of_axis(position: Any, axis: Any) -> LoadPose:
    """The load pose with axis R e1 = `axis` and roll 0 (ZYX: R = Rz(yaw) Ry(pitch))."""
    n = np.asarray(axis, dtype=float)
    pitch, yaw = zyx_pitch_yaw(n / np.linalg.norm(n))
    return LoadPose(np.asarray(position, dtype=float), rotation_zyx(0.0, float(pitch), float(yaw)))


@dataclass(frozen=True)
class ClosedLoopRun:
    """A simulated run of the closed loop (4), sampled every `record_every` steps.

    t: (k,) s.  load_position: (k, ..., 3) p_L, m.  axis: (k, ..., 3) R_L e1.
    storage: (k, ...) V of (18) w.r.t. the final desired pose, J.  final: the last plant state.
    """

    t: np.ndarray
    load_position: np.ndarray
    axis: np.ndarray
    storage: np.ndarray
    final: ElasticState


def simulate_closed_loop(
    plant: ElasticParams,
    law: AdmittanceParams,
    x0: ElasticState,
    desired: LoadPose,
    duration: float,
    dt: float = 0.01,
    t_L: float | None = None,
    start: LoadPose | None = None,
    record_every: int = 10,
) -> ClosedLoopRun:
    """Integrate the paper's closed loop (4) (double-integrator robots, law (3) evaluated at
    every RK4 stage with the true f_i) from x0 (may be batched) for `duration` s.

    With `start` given, π_A moves from π̄_A(start) to π̄_A(desired) by (19) over
    `law.transport_time` from t = 0; otherwise π_A = π̄_A(desired) throughout.
    t_L defaults to `law.internal_force`."""
    if plant.robot_model != "double_integrator":
        raise ValueError("simulate_closed_loop: the paper's loop needs double_integrator robots")
    tl = law.internal_force if t_L is None else t_L
    pi_end = forcing_input(law, desired.position, desired.axis, tl)
    if start is None:
        pi: np.ndarray | Callable[[float], np.ndarray] = pi_end
    else:
        pi_start = forcing_input(law, start.position, start.axis, tl)

        def pi(t: float) -> np.ndarray:
            return pi_start + transport_profile(t / law.transport_time) * (pi_end - pi_start)

    inputs = closed_loop_inputs(law, plant, pi)
    n = round(duration / dt)
    x = x0
    ts, ps, axes, vs = [], [], [], []
    for k in range(n + 1):
        if k % record_every == 0 or k == n:
            ts.append(k * dt)
            ps.append(x.p_load)
            axes.append(x.rot_load[..., :, 0])
            vs.append(storage_function(x, plant, law, desired, tl))
        if k < n:
            x = step(x, inputs, dt, plant, t=k * dt)
    return ClosedLoopRun(np.array(ts), np.array(ps), np.array(axes), np.array(vs), x)


def _perturb(x: ElasticState, z: np.ndarray) -> ElasticState:
    """x moved by minimal coordinates z = (δp_L, δθ, δp_R, δv_L, δω, δv_R) (24,)."""
    th = z[3:6]
    angle = np.linalg.norm(th)
    S = np.array([[0.0, -th[2], th[1]], [th[2], 0.0, -th[0]], [-th[1], th[0], 0.0]])
    if angle > 0.0:
        S2 = S @ S
        E = np.eye(3) + np.sin(angle) / angle * S + (1 - np.cos(angle)) / angle**2 * S2
    else:
        E = np.eye(3)
    return replace(
        x,
        p_load=x.p_load + z[0:3],
        rot_load=x.rot_load @ E,
        p_robots=x.p_robots + z[6:12].reshape(2, 3),
        v_load=x.v_load + z[12:15],
        w_load=x.w_load + z[15:18],
        v_robots=x.v_robots + z[18:24].reshape(2, 3),
    )


def linearised_eigenvalues(
    plant: ElasticParams,
    law: AdmittanceParams,
    eq: Equilibrium,
    desired: LoadPose,
    t_L: float,
    h: float = 1e-6,
) -> np.ndarray:
    """Eigenvalues of the closed loop (4) linearised (central differences) at `eq`, in the
    24 minimal coordinates (δp_L, δθ body, δp_R, δv_L, δω, δv_R), with π_A = π̄_A(desired,
    t_L). The roll about the load axis gives one zero eigenvalue (three for t_L = 0)."""
    pi = forcing_input(law, desired.position, desired.axis, t_L)
    inputs = closed_loop_inputs(law, plant, pi)
    x0 = equilibrium_state(eq)

    def rates(z: np.ndarray) -> np.ndarray:
        x = _perturb(x0, z)
        d = derivative(0.0, x, inputs(0.0, x), plant)
        return np.concatenate((d.v_load, d.w_load, d.v_robots.ravel()))

    A = np.zeros((24, 24))
    A[0:12, 12:24] = np.eye(12)  # δp' = δv, δθ' = δω (first order), δp_R' = δv_R
    for j in range(24):
        e = np.zeros(24)
        e[j] = h
        A[12:24, j] = (rates(e) - rates(-e)) / (2.0 * h)
    return np.linalg.eigvals(A)


def admittance_check_report(
    config: Config, mission: Mission | None = None, zero_tol: float = 1e-6
) -> tuple[str, bool]:
    """`groundstation check` for ``controller.type: admittance``: the equilibria of Theorem 2
    for the configured t_L at the mission's first target, their stability per Theorem 3, and
    the eigenvalues of the paper's closed loop (4) linearised there (double-integrator
    robots; plant = `sim.elastic` truth when `sim.plant` is elastic, else the law's model).

    Returns (text, ok): ok when the desired equilibrium is stable (t_L > 0) and every
    eigenvalue but the roll's zero ones (|λ| < zero_tol) has Re λ < 0.
    """
    law = admittance_params(config)
    mission = load_mission(config.mission_path()) if mission is None else mission
    first = mission.targets[0]
    if first.euler_zyx is not None:
        desired = LoadPose.from_euler(np.array(first.position), *first.euler_zyx)
    else:
        desired = pose_of_axis(first.position, first.direction)
    t_L = law.internal_force
    if config.sim.plant == "elastic":
        plant = elastic_params(config)
    else:
        plant = ElasticParams(
            gravity=law.gravity,
            load_mass=law.load_mass,
            attachments=((law.half_length, 0.0, 0.0), (-law.half_length, 0.0, 0.0)),
            stiffness=law.stiffness,
            rest_lengths=law.rest_lengths,
        )
    plant = replace(plant, robot_model="double_integrator", ground=False)
    pitch, yaw = (math.degrees(float(a)) for a in zyx_pitch_yaw(desired.axis))
    lines = [
        "Admittance law (Tognon et al., Theorems 2-3, with errata): "
        f"t_L = {t_L:g} N, m_L = {law.load_mass:g} kg, |^L b_1| = {law.half_length:g} m, "
        f"k = {law.stiffness[0]:g}/{law.stiffness[1]:g} N/m",
        f"desired load pose: p_L = {_vec(desired.position)} m, pitch {pitch:.2f} deg, "
        f"yaw {yaw:.2f} deg (roll is not controllable)",
        "",
        f"{'equilibrium':<11} {'p_L (m)':<24} {'axis R_L e1':<24} {'|f_1|, |f_2| (N)':<16} "
        f"{'max Re(lambda)':>14}  stable",
    ]
    ok = False
    for eq in equilibria(law, desired, t_L):
        lam = linearised_eigenvalues(plant, law, eq, desired, t_L)
        rest = lam[np.abs(lam) >= zero_tol]
        zeros = int(np.sum(np.abs(lam) < zero_tol))
        top = float(np.max(rest.real)) if rest.size else 0.0
        tens = np.linalg.norm(eq.forces, axis=-1)
        lines.append(
            f"{eq.kind:<11} {_vec(eq.pose.position):<24} {_vec(eq.pose.axis):<24} "
            f"{tens[0]:6.3f}, {tens[1]:6.3f}   {top:14.4g}  {'yes' if eq.stable else 'no'}"
            f"  ({zeros} zero eigenvalue{'s' if zeros != 1 else ''})"
        )
        lines.append(f"    {eq.reason}")
        if eq.kind == "desired":
            ok = eq.stable and top < 0.0
    lines.append("")
    lines.append(
        "PASS: the desired pose is asymptotically stable (Theorem 3)"
        if ok
        else "FAIL: the desired pose is not asymptotically stable (needs t_L > 0, Theorem 3)"
    )
    return "\n".join(lines), ok


def _vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(a):.3f}" for a in v) + ")"
