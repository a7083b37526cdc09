"""Tognon et al.'s admittance law with internal force: Theorems 1-4 and Section VI with
Table I's numbers (groundstation/control/admittance.py, groundstation/analysis/tognon.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.analysis import tognon as ana
from groundstation.control import admittance as adm
from groundstation.signals import Setpoint, SystemState
from mocap.geometry import axis_zyx, rotation_zyx, zyx_pitch_yaw
from sitl.model import elastic as el

G = 9.81
PLANT = el.table1_params()
LAW = adm.table1_law()
DESIRED = ana.LoadPose.from_euler(np.array([0.3, 0.3, 0.2]), 0.0, math.pi / 8, math.pi / 7)
AXIS = np.array(
    [
        math.cos(math.pi / 7) * math.cos(math.pi / 8),
        math.sin(math.pi / 7) * math.cos(math.pi / 8),
        -math.sin(math.pi / 8),
    ]
)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def _initial_conditions(t_L: float) -> list[el.ElasticState]:
    """Four initial states around the desired equilibrium: load shifted 0 to 0.44 m, its
    axis turned 18° to 51°, robots displaced up to 0.3 m; all at rest."""
    eq = ana.equilibria(LAW, DESIRED, t_L)[0]
    x = ana.equilibrium_state(eq)
    offsets = [
        ((0.3, -0.2, 0.1), (0.3, 0.18, 0.3), (0.2, 0.0, 0.0)),
        ((-0.3, 0.2, -0.2), (-0.5, -0.24, 0.0), (0.0, 0.3, 0.0)),
        ((0.1, 0.3, 0.3), (1.0, 0.36, -0.2), (-0.2, 0.0, 0.1)),
        ((0.0, 0.0, 0.0), (0.0, -0.45, 0.0), (0.0, 0.0, 0.0)),
    ]
    out = []
    for dp, (dy, dpitch, droll), dr in offsets:
        R = rotation_zyx(0.0, 0.0, dy) @ DESIRED.rotation @ rotation_zyx(droll, dpitch, 0.0)
        out.append(replace(x, p_load=x.p_load + dp, rot_load=R, p_robots=x.p_robots + np.array(dr)))
    return out


# --- Theorem 1 -----------------------------------------------------------------------------


def test_forcing_input_table1_numbers() -> None:
    """(8): f̄_i = m_L g e3 / 2 ± t_L R̄_L e1; (5): ½ f̄ᵀ r_L = t_L; (7), (6)."""
    assert np.allclose(DESIRED.axis, AXIS, atol=1e-15)
    np.testing.assert_allclose(axis_zyx(math.pi / 8, math.pi / 7), AXIS, atol=1e-15)
    f = adm.equilibrium_forces(LAW, AXIS, 1.5)
    np.testing.assert_allclose(f[0], [1.24858, 0.60128, 3.84048], atol=5e-5)
    np.testing.assert_allclose(f[1], [-1.24858, -0.60128, 4.98853], atol=5e-5)
    assert 0.5 * (f[0] - f[1]) @ AXIS == pytest.approx(1.5, abs=1e-12)
    p_R = adm.equilibrium_robot_positions(LAW, DESIRED.position, AXIS, 1.5)
    # cable i is stretched by |f̄_i| / k_i along f̄_i from B_i = p̄_L ± 0.433 n̄
    for i, s in enumerate((1.0, -1.0)):
        ell = p_R[i] - (DESIRED.position + s * 0.433 * AXIS)
        t = np.linalg.norm(f[i])
        np.testing.assert_allclose(ell, (t / 20.0 + 1.0) * f[i] / t, atol=1e-14)
    pi = adm.forcing_input(LAW, DESIRED.position, AXIS, 1.5)
    np.testing.assert_allclose(pi[0], 15.0 * p_R[0] + f[0], atol=1e-13)
    np.testing.assert_allclose(pi[1], f[1], atol=1e-15)  # K_A2 = 0


@pytest.mark.parametrize("t_L", [1.5, 0.0, -1.0])
def test_desired_pose_is_an_equilibrium(t_L: float) -> None:
    """Theorem 1: with π̄_A of (6) the desired configuration is at rest in the closed loop
    (4); the mocap-based f_i equals the plant's."""
    eq = ana.equilibria(LAW, DESIRED, t_L)[0]
    x = ana.equilibrium_state(eq)
    np.testing.assert_allclose(el.cable_forces(x, PLANT), eq.forces, atol=1e-13)
    np.testing.assert_allclose(
        adm.measured_cable_forces(LAW, x.p_load, AXIS, x.p_robots), eq.forces, atol=1e-13
    )
    pi = adm.forcing_input(LAW, DESIRED.position, AXIS, t_L)
    d = el.derivative(0.0, x, ana.closed_loop_inputs(LAW, PLANT, pi)(0.0, x), PLANT)
    for a in (d.v_load, d.w_load, d.v_robots):
        np.testing.assert_allclose(a, 0.0, atol=1e-13)


# --- Theorems 2 and 3 ----------------------------------------------------------------------


def test_equilibria_and_their_stability() -> None:
    """Theorem 2 (14): the mirrored pose is p̄_L + 2 R̄_L ^L b_1 with the axis reversed, B_1
    and robot 1 where they were; Theorem 3 decides stability by the sign of t_L, and the
    linearised closed loop agrees: one zero eigenvalue (roll, uncontrollable), the rest in
    the left half-plane at the stable equilibrium, some with Re > 0.2 1/s at the other."""
    for t_L in (1.5, -1.0):
        des, mir = ana.equilibria(LAW, DESIRED, t_L)
        assert (des.kind, mir.kind) == ("desired", "mirrored")
        np.testing.assert_allclose(mir.pose.position, [0.3, 0.3, 0.2] + 0.866 * AXIS, atol=1e-14)
        np.testing.assert_allclose(mir.pose.axis, -AXIS, atol=1e-15)
        np.testing.assert_allclose(mir.robot_positions[0], des.robot_positions[0], atol=1e-15)
        assert des.stable is (t_L > 0) and mir.stable is (t_L < 0)
        for eq in (des, mir):
            x = ana.equilibrium_state(eq)
            pi = adm.forcing_input(LAW, DESIRED.position, AXIS, t_L)
            d = el.derivative(0.0, x, ana.closed_loop_inputs(LAW, PLANT, pi)(0.0, x), PLANT)
            np.testing.assert_allclose(d.v_robots, 0.0, atol=1e-12)
            np.testing.assert_allclose(d.w_load, 0.0, atol=1e-12)
            ev = ana.linearised_eigenvalues(PLANT, LAW, eq, DESIRED, t_L)
            assert np.sum(np.abs(ev) < 1e-6) == 1
            if eq.stable:
                assert ev.real.max() < 1e-6
                assert np.sort(ev.real)[-2] < -0.2  # slowest mode with B_L = (0.1, 2, 2)
            else:
                assert ev.real.max() > 0.2
        # V of (18) with the errata factor: V(X⁻) - V(X⁺) = 4 |^L b_1| t_L
        v = [
            ana.storage_function(ana.equilibrium_state(e), PLANT, LAW, DESIRED, t_L)
            for e in (des, mir)
        ]
        assert v[0] == pytest.approx(0.0, abs=1e-12)
        assert v[1] - v[0] == pytest.approx(4 * 0.433 * t_L, abs=1e-12)


def test_zero_internal_force_is_a_continuum() -> None:
    """t_L = 0 (Remark 3): every attitude is an equilibrium, three zero eigenvalues."""
    des, mir = ana.equilibria(LAW, DESIRED, 0.0)
    assert not des.stable and not mir.stable and "Remark 3" in des.reason
    ev = ana.linearised_eigenvalues(PLANT, LAW, des, DESIRED, 0.0)
    assert np.sum(np.abs(ev) < 1e-6) == 3
    assert ev.real.max() < 1e-6


# --- Section VI ----------------------------------------------------------------------------


def test_positive_internal_force_converges() -> None:
    """t_L = 1.5 N: from four initial conditions (axis errors 18° to 51°) the load reaches the
    desired pose: position error < 0.1 mm and pitch, yaw errors < 0.01° after 40 s."""
    x0 = el.stack_states(_initial_conditions(1.5))
    assert _angle_deg(x0.rot_load[:, :, 0], AXIS).min() > 18.0
    run = ana.simulate_closed_loop(PLANT, LAW, x0, DESIRED, 40.0, t_L=1.5)
    x = run.final
    assert np.linalg.norm(x.p_load - DESIRED.position, axis=-1).max() < 1e-4
    pitch, yaw = zyx_pitch_yaw(x.rot_load[..., :, 0])
    np.testing.assert_allclose(np.degrees(pitch), 180 / 8, atol=0.01)
    np.testing.assert_allclose(np.degrees(yaw), 180 / 7, atol=0.01)
    assert np.abs(x.v_robots).max() < 1e-4 and np.abs(x.w_load).max() < 1e-4
    # the storage function fell from > 0.7 J to ~0
    assert run.storage[0].min() > 0.7 and run.storage[-1].max() < 1e-6


def test_zero_internal_force_stops_where_it_started() -> None:
    """t_L = 0: the system comes to rest (velocities < 1e-6) in an attitude that depends on
    the initial condition, never the desired one (all axis errors > 15°, the final axes
    > 15° apart from each other); B_1 and the master end at their set positions (14)."""
    x0 = el.stack_states(_initial_conditions(0.0))
    run = ana.simulate_closed_loop(PLANT, LAW, x0, DESIRED, 30.0, t_L=0.0)
    x = run.final
    assert np.abs(x.v_robots).max() < 1e-6 and np.abs(x.w_load).max() < 1e-6
    err = _angle_deg(x.rot_load[:, :, 0], AXIS)
    assert err.min() > 15.0
    axes = x.rot_load[:, :, 0]
    apart = np.degrees(np.arccos(np.clip(axes @ axes.T, -1.0, 1.0)))[np.triu_indices(4, 1)]
    assert apart.min() > 15.0
    b1 = el.attachment_points(x, PLANT)[:, 0]
    np.testing.assert_allclose(
        b1, np.broadcast_to(DESIRED.position + 0.433 * AXIS, b1.shape), atol=1e-5
    )
    p_R1 = adm.equilibrium_robot_positions(LAW, DESIRED.position, AXIS, 0.0)[0]
    np.testing.assert_allclose(x.p_robots[:, 0], np.broadcast_to(p_R1, (4, 3)), atol=1e-5)


@pytest.mark.slow
def test_negative_internal_force_turns_the_load_over() -> None:
    """t_L = -1 N: from the four initial conditions and from one 1 mm / 0.06° off the desired
    pose, the load never settles at the desired pose: it ends in the mirrored equilibrium,
    0.866 m away with its axis reversed (Theorem 3)."""
    eq = ana.equilibria(LAW, DESIRED, -1.0)
    near = ana.equilibrium_state(eq[0])
    near = replace(
        near,
        p_load=near.p_load + np.array([1e-3, 0.0, 0.0]),
        rot_load=rotation_zyx(0.0, 0.0, 1e-3) @ near.rot_load,
    )
    x0 = el.stack_states([*_initial_conditions(-1.0), near])
    run = ana.simulate_closed_loop(PLANT, LAW, x0, DESIRED, 70.0, t_L=-1.0)
    x = run.final
    assert np.linalg.norm(x.p_load - DESIRED.position, axis=-1).min() > 0.86
    assert _angle_deg(x.rot_load[:, :, 0], AXIS).min() > 179.0
    np.testing.assert_allclose(x.p_load, np.broadcast_to(eq[1].pose.position, (5, 3)), atol=1e-3)


# --- Theorem 4 and the storage function -----------------------------------------------------


@pytest.mark.parametrize("t_L", [1.5, 0.0, -1.0])
def test_storage_function_never_increases(t_L: float) -> None:
    """(18) with the factor 2|^L b_1|: along the closed loop with constant π̄_A, V never rises
    by more than 1e-9 J in a step and its fall matches ∫(v_Rᵀ B_A v_R + ω_Lᵀ B_L ω_L) dt
    to 1e-4 (relative), over 8 s from four initial conditions."""
    x = el.stack_states(_initial_conditions(t_L))
    pi = adm.forcing_input(LAW, DESIRED.position, AXIS, t_L)
    inputs = ana.closed_loop_inputs(LAW, PLANT, pi)
    B_A = np.array(LAW.virtual_damping)
    B_L = np.array(PLANT.load_damping)

    def dissipation(s: el.ElasticState) -> np.ndarray:
        return np.sum(B_A * s.v_robots**2, axis=(-2, -1)) + np.sum(B_L * s.w_load**2, axis=-1)

    dt = 0.01
    v_prev = ana.storage_function(x, PLANT, LAW, DESIRED, t_L)
    v0 = v_prev
    lost = np.zeros(4)
    d_prev = dissipation(x)
    for k in range(800):
        x = el.step(x, inputs, dt, PLANT, t=k * dt)
        v = ana.storage_function(x, PLANT, LAW, DESIRED, t_L)
        assert np.all(v <= v_prev + 1e-9)
        d = dissipation(x)
        lost += 0.5 * dt * (d + d_prev)
        d_prev, v_prev = d, v
    np.testing.assert_allclose(v0 - v_prev, lost, rtol=1e-4)
    assert np.all(v0 - v_prev > 0.3)


@pytest.mark.parametrize("t_L", [1.5, 0.0])
def test_transport_with_smooth_master_input(t_L: float) -> None:
    """(19): the master's π_A1 moves from π̄_A1(p̄_L) to π̄_A1(p̄'_L = (4.5, 4.5, 5) m) over
    10 s. The motion stays bounded (load speed < 2 m/s, V < V(0)); once the input is constant
    the system settles: for t_L = 1.5 N at the new pose (< 0.1 mm, < 0.01°), for t_L = 0 at
    rest in another attitude (> 10° off)."""
    target = ana.LoadPose(np.array([4.5, 4.5, 5.0]), DESIRED.rotation)
    x0 = ana.equilibrium_state(ana.equilibria(LAW, DESIRED, t_L)[0])
    x0 = replace(x0, rot_load=rotation_zyx(0.0, 0.0, 0.01) @ x0.rot_load)
    run = ana.simulate_closed_loop(
        PLANT, LAW, x0, target, 50.0, t_L=t_L, start=DESIRED, record_every=1
    )
    speed = np.linalg.norm(np.diff(run.load_position, axis=0), axis=-1) / 0.01
    assert speed.max() < 2.0
    assert run.storage.max() <= run.storage[0] + 1e-9
    x = run.final
    assert np.abs(x.v_robots).max() < 1e-4 and np.abs(x.w_load).max() < 1e-4
    err = _angle_deg(x.rot_load[:, 0], AXIS)
    if t_L > 0:
        assert np.linalg.norm(x.p_load - target.position) < 1e-4 and err < 0.01
    else:
        assert err > 10.0


# --- the law as the ground station runs it ---------------------------------------------------


def _sense(t: float, x: el.ElasticState) -> SystemState:
    """What the estimator would report (truth here): bar pose and axis, vehicles."""
    return SystemState(
        t=t,
        capture_time=t,
        p=x.p_load,
        v=x.v_load,
        n=x.rot_load[:, 0],
        omega=x.rot_load @ x.w_load,
        p_uav=x.p_robots,
        v_uav=x.v_robots,
        yaw_uav=np.zeros(2),
        cable_dirs=np.zeros((2, 3)),
    )


def test_law_at_equilibrium_commands_hover_forces() -> None:
    """At the equilibrium the filter stays put and u_i = f̄_i + m_Ri g e3 (the vehicle
    carries its weight and the cable's pull)."""
    law = adm.AdmittanceLaw(LAW)
    x = ana.equilibrium_state(ana.equilibria(LAW, DESIRED, 1.5)[0])
    sp = Setpoint(0.0, DESIRED.position, AXIS)
    s = law.initial_state(_sense(0.0, x), sp)
    s2, out = law.step(s, _sense(0.0, x), sp, 0.01)
    f = adm.equilibrium_forces(LAW, AXIS, 1.5)
    m = np.array(LAW.robot_masses)[:, None]
    np.testing.assert_allclose(out.force, f + m * G * np.array([0, 0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(s2.p_ref, x.p_robots, atol=1e-14)
    np.testing.assert_allclose(out.position_error, 0.0, atol=1e-14)


def test_setpoint_change_starts_a_smooth_transport() -> None:
    """A new set-point blends π_A by the quintic of (19): value 1/2 at t_f/2, ends exact."""
    assert adm.transport_profile(0.0) == 0.0 and adm.transport_profile(1.0) == 1.0
    assert adm.transport_profile(0.5) == pytest.approx(0.5)
    assert adm.transport_profile(-1.0) == 0.0 and adm.transport_profile(2.0) == 1.0
    law = adm.AdmittanceLaw(LAW)
    x = ana.equilibrium_state(ana.equilibria(LAW, DESIRED, 1.5)[0])
    sp0 = Setpoint(0.0, DESIRED.position, AXIS)
    s = law.initial_state(_sense(0.0, x), sp0)
    sp1 = Setpoint(1.0, np.array([4.5, 4.5, 5.0]), AXIS)
    s, _ = law.step(s, _sense(1.0, x), sp1, 0.01)
    pi0 = adm.forcing_input(LAW, sp0.p, AXIS, 1.5)
    pi1 = adm.forcing_input(LAW, sp1.p, AXIS, 1.5)
    np.testing.assert_allclose(law.forcing(s, 1.0 + 5.0), 0.5 * (pi0 + pi1), atol=1e-12)
    np.testing.assert_allclose(law.forcing(s, 1.0 + 10.0), pi1, atol=1e-12)
    np.testing.assert_allclose(pi1[1], pi0[1], atol=1e-15)  # the slave's input is unchanged


def test_from_rest_the_filter_holds_the_vehicles_then_19_carries_pi_to_the_target() -> None:
    """`from_rest` (fly's lift-off): on the floor with slack cables π_A starts at K_A p_R, so
    the filter (3) has no acceleration where the vehicles stand (each vehicle commands its
    weight only); (19) brings π_A to π̄_A of the set-point after t_f, the slave's from 0."""
    law = adm.AdmittanceLaw(LAW)
    floor = el.on_floor_state(replace(PLANT, ground=True))
    sp = Setpoint(0.0, DESIRED.position, AXIS)
    s = law.initial_state(_sense(0.0, floor), sp, from_rest=True)
    s2, out = law.step(s, _sense(0.0, floor), sp, 0.01)
    m = np.array(LAW.robot_masses)[:, None]
    np.testing.assert_allclose(out.force, m * G * np.array([0, 0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(s2.v_ref, 0.0, atol=1e-14)
    np.testing.assert_allclose(law.forcing(s2, 0.0)[1], 0.0, atol=1e-15)  # slave: no pull
    pi = adm.forcing_input(LAW, DESIRED.position, AXIS, 1.5)
    np.testing.assert_allclose(law.forcing(s2, LAW.transport_time), pi, atol=1e-12)


def test_a_moving_setpoint_sets_pi_at_once() -> None:
    """A set-point with a rate (the supervisor's descent) is smooth already: π_A is π̄_A of
    it at once, where a held one starts (19) from the current π_A."""
    law = adm.AdmittanceLaw(LAW)
    x = ana.equilibrium_state(ana.equilibria(LAW, DESIRED, 1.5)[0])
    s = law.initial_state(_sense(0.0, x), Setpoint(0.0, DESIRED.position, AXIS))
    lower = DESIRED.position - np.array([0.0, 0.0, 0.01])
    moving = Setpoint(1.0, lower, AXIS, v=np.array([0.0, 0.0, -0.15]), n_dot=np.zeros(3))
    s, _ = law.step(s, _sense(1.0, x), moving, 0.01)
    np.testing.assert_allclose(
        law.forcing(s, 1.0), adm.forcing_input(LAW, lower, AXIS, 1.5), atol=1e-12
    )


def test_slave_stiffness_must_be_zero() -> None:
    with pytest.raises(ValueError, match="K_A2"):
        adm.table1_law(virtual_stiffness=((15.0, 15.0, 15.0), (1.0, 1.0, 1.0)))


def test_attitude_loop_vehicles_follow_the_filter() -> None:
    """Our vehicles instead of the paper's double integrators: point masses with the attitude
    loop (36), k_θ = 10 1/s, feeling the cable; the law runs at 100 Hz with the mocap-based
    f_i and its force goes in as thrust |u_i| along u_i/|u_i|. From a 0.3 m, 21° error the
    load still reaches the desired pose: < 2 mm and < 0.2° after 25 s."""
    plant = el.table1_params(robot_model="attitude_loop", attitude_gain=10.0)
    law = adm.AdmittanceLaw(LAW)
    eq = ana.equilibria(LAW, DESIRED, 1.5)[0]
    x = ana.equilibrium_state(eq)
    x = replace(
        x,
        rot_load=rotation_zyx(0.0, 0.0, 0.4) @ DESIRED.rotation,
        p_load=x.p_load + np.array([0.2, -0.2, 0.1]),
        p_robots=x.p_robots + np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]),
    )
    sp = Setpoint(0.0, DESIRED.position, AXIS)
    s = law.initial_state(_sense(0.0, x), sp)
    dt = 0.01
    for k in range(2500):
        s, out = law.step(s, _sense(k * dt, x), sp, dt)
        u = el.ElasticInputs(thrust=np.linalg.norm(out.force, axis=-1), direction=out.force)
        x = el.step(x, u, dt / 2, plant)
        x = el.step(x, u, dt / 2, plant)
    assert np.linalg.norm(x.p_load - DESIRED.position) < 2e-3
    assert _angle_deg(x.rot_load[:, 0], AXIS) < 0.2
    assert np.abs(out.position_error).max() < 1e-3


def _array_step(
    law: adm.AdmittanceLaw, s: adm.AdmittanceState, x: SystemState, dt: float
) -> tuple[np.ndarray, ...]:
    """The law's tick written with the array functions (its definition): force, e_p, e_v,
    the next p_ref and v_ref."""
    prm = law.params
    f = adm.measured_cable_forces(prm, x.p, x.n, x.p_uav)
    a = adm.admittance_acceleration(prm, s.p_ref, s.v_ref, f, law.forcing(s, x.t))
    v_ref = s.v_ref + dt * a
    m = np.asarray(prm.robot_masses)[:, None]
    e_p, e_v = x.p_uav - s.p_ref, x.v_uav - s.v_ref
    force = (
        m * (a + prm.gravity * np.array([0.0, 0.0, 1.0]))
        + f
        - m * (prm.tracking_kp * e_p + prm.tracking_kd * e_v)
    )
    return force, e_p, e_v, s.p_ref + dt * v_ref, v_ref


def test_step_is_the_array_functions_bit_for_bit() -> None:
    """`AdmittanceLaw.step` (the compiled `admittance_tick`) gives exactly the numbers of the
    array functions (1), (3), (19), and so does `admittance_tick` run as plain Python: taut
    and slack cables, in the middle of a transport, moving filter."""
    law = adm.AdmittanceLaw(LAW)
    rng = np.random.default_rng(14)
    eq = ana.equilibrium_state(ana.equilibria(LAW, DESIRED, 1.5)[0])
    sp0 = Setpoint(0.0, DESIRED.position, AXIS)
    sp1 = Setpoint(0.0, DESIRED.position + np.array([0.5, 0.0, 0.2]), AXIS)
    for trial in range(40):
        x0 = replace(eq, p_robots=eq.p_robots + rng.normal(size=(2, 3)) * 0.3)
        if trial % 5 == 0:  # both cables slack: the robots halfway to their attachment points
            b = eq.p_load + LAW.half_length * np.array([[1.0], [-1.0]]) * eq.rot_load[:, 0]
            x0 = replace(x0, p_robots=b + 0.5 * (eq.p_robots - b))
            assert not adm.measured_cable_forces(LAW, eq.p_load, AXIS, x0.p_robots).any()
        x = replace(_sense(0.0, x0), v_uav=rng.normal(size=(2, 3)))
        s = law.initial_state(x, sp0)
        s = replace(s, v_ref=rng.normal(size=(2, 3)), p_ref=s.p_ref + rng.normal(size=(2, 3)))
        if trial % 2:  # a transport (19) under way
            s, _ = law.step(s, x, sp1, 0.01)
            x = replace(x, t=float(rng.uniform(0.0, 12.0)))
        expected = _array_step(law, s, x, 0.01)
        s2, out = law.step(s, x, sp1 if trial % 2 else sp0, 0.01)
        got = (out.force, out.position_error, out.velocity_error, s2.p_ref, s2.v_ref)
        for a, b in zip(got, expected, strict=True):
            np.testing.assert_array_equal(a, b)
        blend = adm.transport_profile((x.t - s.blend_start) / LAW.transport_time)
        args = (x.p, x.n, x.p_uav, x.v_uav, s.p_ref, s.v_ref, s.pi_from, s.pi_to)
        plain = adm.admittance_tick(*args, adm.law_constants(LAW), blend, 0.01)
        np.testing.assert_array_equal(plain, np.concatenate([g.ravel() for g in got]))
