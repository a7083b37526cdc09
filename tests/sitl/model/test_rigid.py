"""The rigid-cable plant of P&D (1)-(9) against the paper (with docs/errata.md's corrections)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.kernels import uncompiled
from sitl.model.rigid import (
    RigidParams,
    RigidState,
    cable_directions,
    cable_tensions,
    compiled_step,
    derivative,
    derivative_flat,
    equilibrium,
    from_flat,
    plant_constants,
    project,
    project_flat,
    to_flat,
)
from tests.support import paper_rigid_params

G = 9.81
# Section X: IRIS+ M = 1.442 kg, bar m = 0.33 kg of length 2 m, l = 1.4 m, d = ±1 m.
EXPERIMENT = paper_rigid_params()
UNEQUAL = RigidParams(
    gravity=G,
    bar_mass=0.41,
    bar_inertia=0.09,
    vehicle_masses=(1.2, 1.7),
    cable_lengths=(1.1, 1.6),
    attachments=(0.7, -1.2),
)
E3 = np.array([0.0, 0.0, 1.0])


def _flat_derivative(state: RigidState, forces: np.ndarray, params: RigidParams) -> np.ndarray:
    return np.concatenate(
        [
            getattr(derivative(0.0, state, forces, params), k).ravel()
            for k in ("p", "v", "n", "omega", "p_uav", "v_uav")
        ]
    )


def _random_state(rng: np.random.Generator, params: RigidParams) -> RigidState:
    """A random point of the constraint set (1), built directly (not with `project`)."""
    (d1, d2), (l1, l2) = params.attachments, params.cable_lengths
    p = rng.normal(size=3)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    w = rng.normal(size=3)
    w -= (w @ n) * n
    v = rng.normal(size=3)
    dirs = rng.normal(size=(2, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) + 0.5
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    p_uav = np.stack(
        [p + d * n + L * ni for d, L, ni in zip((d1, d2), (l1, l2), dirs, strict=True)]
    )
    v_uav = []
    for d, ni in zip((d1, d2), dirs, strict=True):
        rel = rng.normal(size=3)
        rel -= (rel @ ni) * ni
        v_uav.append(v + d * np.cross(w, n) + rel)
    return RigidState(p=p, v=v, n=n, omega=w, p_uav=p_uav, v_uav=np.array(v_uav))


def _direct_tensions(state: RigidState, forces: np.ndarray, params: RigidParams) -> np.ndarray:
    """Newton-Euler with Lagrange multipliers, solved as one linear system.

    Unknowns: a, α, a1, a2 (accelerations), T1, T2 (cable tensions) and μ (the axial torque
    that keeps nᵀω = 0). Equations: the bodies' dynamics, and the second time derivatives of
    the constraints of (1): d²/dt² ½|q_i|² = q_iᵀq_i'' + |q_i'|² = 0 with
    q_i'' = a_i − a − d_i (α × n + ω × (ω × n)), and d/dt nᵀω = nᵀα = 0.
    """
    m, J, g = params.bar_mass, params.bar_inertia, params.gravity
    ms, ds = params.vehicle_masses, params.attachments
    n, w = state.n, state.omega
    q = [state.p_uav[i] - state.p - ds[i] * n for i in (0, 1)]
    qd = [state.v_uav[i] - state.v - ds[i] * np.cross(w, n) for i in (0, 1)]
    nd = [qi / np.linalg.norm(qi) for qi in q]
    A = np.zeros((15, 15))
    b = np.zeros(15)
    I3 = np.eye(3)
    # rows 0-2: m a - T1 n1 - T2 n2 = -m g e3
    A[0:3, 0:3] = m * I3
    A[0:3, 12] = -nd[0]
    A[0:3, 13] = -nd[1]
    b[0:3] = -m * g * E3
    # rows 3-5: J α - Σ d_i T_i (n × n_i) - μ n = 0
    A[3:6, 3:6] = J * I3
    A[3:6, 12] = -ds[0] * np.cross(n, nd[0])
    A[3:6, 13] = -ds[1] * np.cross(n, nd[1])
    A[3:6, 14] = -n
    # rows 6-11: m_i a_i + T_i n_i = u_i - m_i g e3
    for i in (0, 1):
        r = slice(6 + 3 * i, 9 + 3 * i)
        A[r, r] = ms[i] * I3
        A[r, 12 + i] = nd[i]
        b[r] = forces[i] - ms[i] * g * E3
    # rows 12-13: q_iᵀ (a_i - a - d_i α × n) = -|q_i'|² + d_i q_iᵀ (ω × (ω × n))
    for i in (0, 1):
        A[12 + i, 6 + 3 * i : 9 + 3 * i] = q[i]
        A[12 + i, 0:3] = -q[i]
        # q · (α × n) = α · (n × q)
        A[12 + i, 3:6] = -ds[i] * np.cross(n, q[i])
        b[12 + i] = -qd[i] @ qd[i] + ds[i] * q[i] @ np.cross(w, np.cross(w, n))
    # row 14: nᵀα = 0
    A[14, 3:6] = n
    return np.linalg.solve(A, b)[12:14]


def _errata_tensions(state: RigidState, forces: np.ndarray, params: RigidParams) -> np.ndarray:
    """(7) exactly as docs/errata.md writes it (with its d1/d2 factors), in numpy."""
    m, J = params.bar_mass, params.bar_inertia
    (m1, m2), (l1, l2), (d1, d2) = (
        params.vehicle_masses,
        params.cable_lengths,
        params.attachments,
    )
    n1, n2 = cable_directions(state, params)
    n, w = state.n, state.omega
    a, bb = np.cross(n, n1), np.cross(n, n2)
    c = n1 @ n2
    MT = (
        np.diag([m / m1, m / m2])
        + np.array([[1.0, c], [c, 1.0]])
        + (m * d1 * d2 / J) * np.array([[(d1 / d2) * a @ a, a @ bb], [a @ bb, (d2 / d1) * bb @ bb]])
    )
    r1 = state.v_uav[0] - (state.v + d1 * np.cross(w, n))
    r2 = state.v_uav[1] - (state.v + d2 * np.cross(w, n))
    rhs = np.array(
        [
            (m / m1) * n1 @ forces[0] + m * (r1 @ r1) / l1 + m * d1 * (w @ w) * (n @ n1),
            (m / m2) * n2 @ forces[1] + m * (r2 @ r2) / l2 + m * d2 * (w @ w) * (n @ n2),
        ]
    )
    return np.linalg.solve(MT, rhs)


@pytest.mark.parametrize(
    ("params", "p_star", "n_star"),
    [
        (EXPERIMENT, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),  # (8) as printed
        (EXPERIMENT, (0.0, 0.0, 0.4), (0.0, 1.0, 0.0)),  # Section X start, Remark 1
        (UNEQUAL, (0.3, -1.2, 2.0), (math.cos(0.7), math.sin(0.7), 0.0)),
    ],
)
def test_equilibrium_is_an_equilibrium(params, p_star, n_star):
    state, forces = equilibrium(params, np.array(p_star), np.array(n_star))
    assert np.abs(_flat_derivative(state, forces, params)).max() < 1e-12
    # (9): u1 = (m1 + m d2/(d2 - d1)) g e3, u2 = (m2 + m d1/(d1 - d2)) g e3
    m, (m1, m2), (d1, d2) = params.bar_mass, params.vehicle_masses, params.attachments
    np.testing.assert_allclose(forces[0], (m1 + m * d2 / (d2 - d1)) * G * E3, atol=1e-12)
    np.testing.assert_allclose(forces[1], (m2 + m * d1 / (d1 - d2)) * G * E3, atol=1e-12)
    # tensions carry the bar: T_i = (u_i - m_i g e3)_z, summing to m g
    T = cable_tensions(state, forces, params)
    np.testing.assert_allclose(T.sum(), params.bar_mass * G, rtol=1e-12)
    np.testing.assert_allclose(T, forces[:, 2] - np.array(params.vehicle_masses) * G, rtol=1e-12)
    # the equilibrium must be on (1)
    np.testing.assert_allclose(to_flat(project(state, params)), to_flat(state), atol=1e-15)


def test_experiment_tension_at_rest_is_1_619_N():
    state, forces = equilibrium(EXPERIMENT, np.array([0.0, 0.0, 0.4]), np.array([0.0, 1.0, 0.0]))
    T = cable_tensions(state, forces, EXPERIMENT)
    np.testing.assert_allclose(T, [1.619, 1.619], atol=5e-4)
    np.testing.assert_allclose(T, [0.33 * G / 2] * 2, rtol=1e-12)


@pytest.mark.parametrize("params", [EXPERIMENT, UNEQUAL])
def test_tensions_match_direct_constraint_solve(params):
    rng = np.random.default_rng(7)
    for _ in range(50):
        state = _random_state(rng, params)
        forces = rng.normal(scale=8.0, size=(2, 3)) + 15.0 * E3
        T = cable_tensions(state, forces, params)
        np.testing.assert_allclose(
            T, _direct_tensions(state, forces, params), rtol=1e-10, atol=1e-10
        )
        np.testing.assert_allclose(
            T, _errata_tensions(state, forces, params), rtol=1e-10, atol=1e-10
        )


@pytest.mark.parametrize("params", [EXPERIMENT, UNEQUAL])
def test_vector_field_is_tangent_to_constraints(params):
    """Z(z, u) ∈ T_z Z: the first and second derivatives of every constraint of (1) vanish
    (checked by the tangent-set conditions of (2) and by a finite difference of Z)."""
    rng = np.random.default_rng(11)
    c = plant_constants(params)
    (d1, d2) = params.attachments
    for _ in range(20):
        s = _random_state(rng, params)
        u = rng.normal(scale=8.0, size=(2, 3)) + 15.0 * E3
        dz = derivative(0.0, s, u, params)
        assert abs(dz.n @ s.n) < 1e-12
        assert abs(dz.n @ s.omega + s.n @ dz.omega) < 1e-12
        for i, d in enumerate((d1, d2)):
            q = s.p_uav[i] - (s.p + d * s.n)
            qd = s.v_uav[i] - (s.v + d * np.cross(s.omega, s.n))
            assert abs(q @ (dz.p_uav[i] - (dz.p + d * dz.n))) < 1e-12
            qdd = dz.v_uav[i] - (dz.v + d * np.cross(dz.omega, s.n) + d * np.cross(s.omega, dz.n))
            assert abs(qdd @ q + qd @ (dz.p_uav[i] - (dz.p + d * dz.n))) < 1e-9
        # the vector field is what derivative_flat returns
        flat = derivative_flat(to_flat(s), tuple(u.ravel().tolist()), c)
        np.testing.assert_allclose(flat, _flat_derivative(s, u, params), atol=1e-14)


def test_remark_1_symmetry():
    """Remark 1: rotating about e3 and translating the state, and rotating the input (errata:
    u -> R u), rotates the vector field."""
    rng = np.random.default_rng(3)
    th = 1.1
    R = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    shift = np.array([0.4, -2.0, 1.5])
    for _ in range(10):
        s = _random_state(rng, UNEQUAL)
        u = rng.normal(scale=8.0, size=(2, 3)) + 15.0 * E3
        sr = RigidState(
            p=R @ s.p + shift,
            v=R @ s.v,
            n=R @ s.n,
            omega=R @ s.omega,
            p_uav=s.p_uav @ R.T + shift,
            v_uav=s.v_uav @ R.T,
        )
        d0 = derivative(0.0, s, u, UNEQUAL)
        d1 = derivative(0.0, sr, u @ R.T, UNEQUAL)
        for k in ("p", "v", "n", "omega"):
            np.testing.assert_allclose(getattr(d1, k), R @ getattr(d0, k), atol=1e-12)
        for k in ("p_uav", "v_uav"):
            np.testing.assert_allclose(getattr(d1, k), getattr(d0, k) @ R.T, atol=1e-12)


def _residuals(x: list[float], params: RigidParams) -> float:
    s = from_flat(x)
    res = [abs(np.linalg.norm(s.n) - 1.0), abs(s.n @ s.omega)]
    for i, (d, L) in enumerate(zip(params.attachments, params.cable_lengths, strict=True)):
        q = s.p_uav[i] - (s.p + d * s.n)
        qd = s.v_uav[i] - (s.v + d * np.cross(s.omega, s.n))
        res += [abs(np.linalg.norm(q) - L), abs(q @ qd)]
    return max(res)


def test_project_is_mass_weighted_and_idempotent():
    rng = np.random.default_rng(5)
    m, (m1, m2) = UNEQUAL.bar_mass, UNEQUAL.vehicle_masses
    c = plant_constants(UNEQUAL)
    for _ in range(10):
        x = to_flat(_random_state(rng, UNEQUAL))
        y = [a + 1e-5 * b for a, b in zip(x, rng.normal(size=24), strict=True)]
        # only cable and velocity violations (the projection's mass-weighted part)
        y[6:12] = x[6:12]
        z = project_flat(y, c)
        assert _residuals(z, UNEQUAL) < 1e-12
        np.testing.assert_allclose(project_flat(z, c), z, atol=1e-14)
        s0, s1 = from_flat(y), from_flat(z)
        mom = lambda s: m * s.v + m1 * s.v_uav[0] + m2 * s.v_uav[1]  # noqa: E731
        com = lambda s: m * s.p + m1 * s.p_uav[0] + m2 * s.p_uav[1]  # noqa: E731
        np.testing.assert_allclose(mom(s1), mom(s0), atol=1e-13)
        np.testing.assert_allclose(com(s1), com(s0), atol=1e-9)


def _step(x, u, h, c):
    """One compiled RK4 step and the projection (`step_flat`), inputs held."""
    u = tuple(u)
    return compiled_step()(np.asarray(x, dtype=float), u, u, u, h, c)


def test_constraints_hold_over_60_s_with_varying_forces():
    params = UNEQUAL
    c = plant_constants(params)
    state, forces = equilibrium(params, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    x = to_flat(state)
    h = 0.005
    worst = 0.0
    for k in range(int(60.0 / h)):
        t = k * h
        u = forces + np.array(
            [
                [1.5 * math.sin(1.3 * t), 1.0 * math.cos(0.7 * t), 0.8 * math.sin(2.1 * t)],
                [-1.2 * math.sin(0.9 * t), 1.4 * math.sin(1.7 * t), -0.6 * math.cos(1.1 * t)],
            ]
        )
        x = _step(x, u.ravel().tolist(), h, c)
        if k % 50 == 0:
            worst = max(worst, _residuals(x, params))
    worst = max(worst, _residuals(x, params))
    assert worst < 1e-9
    # the flight was not trivial: the bar swung and tilted
    s = from_flat(x)
    assert np.linalg.norm(s.v) + np.linalg.norm(s.omega) > 0.05


def _energy_drift(h: float) -> tuple[float, float]:
    """Largest |H(t) - H(0)| over 10 s and the final kinetic energy, step h."""
    params = UNEQUAL
    c = plant_constants(params)
    state, forces = equilibrium(params, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    forces = forces + np.array([[0.3, -0.2, 0.4], [-0.1, 0.25, 0.2]])
    # start swinging: kick the velocities and put them back on (1)
    x = to_flat(state)
    x[3:6] = [0.3, -0.2, 0.1]
    x[9:12] = [0.4, 0.0, 0.6]
    x[18:24] = [0.5, 0.1, 0.0, -0.2, 0.3, 0.2]
    x = project_flat(x, c)
    u = [float(a) for a in forces.ravel()]
    m, J, (m1, m2) = params.bar_mass, params.bar_inertia, params.vehicle_masses

    def H(x):
        s = from_flat(x)
        ke = 0.5 * (m * s.v @ s.v + J * s.omega @ s.omega)
        ke += 0.5 * (m1 * s.v_uav[0] @ s.v_uav[0] + m2 * s.v_uav[1] @ s.v_uav[1])
        pe = G * (m * s.p[2] + m1 * s.p_uav[0, 2] + m2 * s.p_uav[1, 2])
        return ke + pe - forces[0] @ s.p_uav[0] - forces[1] @ s.p_uav[1], ke

    h0, _ = H(x)
    drift = 0.0
    for _ in range(round(10.0 / h)):
        x = _step(x, u, h, c)
        drift = max(drift, abs(H(x)[0] - h0))
    return drift, H(x)[1]


def test_work_energy_balance_with_constant_forces():
    """With constant u_i the input is conservative: H = ½ Σ m v² + ½ J |ω|² + g Σ m z − Σ u_iᵀp_i
    is constant along (6) (the tensions do no net work). RK4 + projection keeps it to the
    integrator's tolerance, shrinking like h⁴ or faster."""
    drift5, ke = _energy_drift(0.005)
    drift10, _ = _energy_drift(0.01)
    assert ke > 1.0  # the work done by the inputs became kinetic energy
    assert drift5 < 1e-8
    assert drift10 < 1e-6
    assert drift10 / drift5 > 2.0**3.5


def test_compiled_step_equals_its_uncompiled_self():
    """The world's kernel (`step_flat`: RK4 + projection in one compiled call) against the
    same code run as Python, large violations included: the same IEEE operations (sqrt
    correctly rounded in both), so 1e-12 relative leaves room only for a library's last bit."""
    rng = np.random.default_rng(11)
    kernel = compiled_step()
    plain = uncompiled(kernel)
    for params in (EXPERIMENT, UNEQUAL):
        c = plant_constants(params)
        for _ in range(50):
            x = np.array(to_flat(_random_state(rng, params)))
            u = tuple(rng.normal(0.0, 8.0, size=6).tolist())
            uh = tuple(a + 0.1 for a in u)
            u1 = tuple(a - 0.2 for a in u)
            h = float(rng.uniform(1e-4, 0.01))
            np.testing.assert_allclose(
                kernel(x, u, uh, u1, h, c), plain(x, u, uh, u1, h, c), rtol=1e-12, atol=1e-14
            )
