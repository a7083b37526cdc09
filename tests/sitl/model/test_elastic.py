"""The elastic-cable plant of Tognon et al. (1)-(2) with ground contact (sitl/model/elastic.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mocap.geometry import rotation_zyx
from sitl.kernels import uncompiled
from sitl.model import elastic as el
from sitl.model import elastic_kernels as ek

G = 9.81


def test_table1_defaults() -> None:
    p = el.table1_params()
    assert p.load_mass == 0.9 and p.load_inertia == (0.112, 5.681, 5.681)
    assert p.stiffness == (20.0, 20.0) and p.rest_lengths == (1.0, 1.0)
    assert p.robot_masses == (1.02, 0.993)
    assert p.attachments == ((0.433, 0.0, 0.0), (-0.433, 0.0, 0.0))
    with pytest.raises(ValueError, match="robot_model"):
        el.table1_params(robot_model="rotor")


def test_cable_force_is_unilateral_and_on_the_load() -> None:
    p = el.table1_params()
    x = el.hover_state(p, np.zeros(3), np.eye(3))
    f = el.cable_forces(x, p)
    # each cable carries half the weight, pulling the load up towards its robot (1)
    np.testing.assert_allclose(f, [[0, 0, 0.9 * G / 2]] * 2, atol=1e-12)
    np.testing.assert_allclose(x.p_robots[:, 2], 1.0 + 0.9 * G / 2 / 20.0, atol=1e-12)
    slack = replace(x, p_robots=x.p_robots - [0.0, 0.0, 0.5])
    np.testing.assert_array_equal(el.cable_forces(slack, p), 0.0)
    # cable damping acts only while taut and never pushes
    damped = el.table1_params(cable_damping=(5.0, 5.0))
    moving = replace(x, v_robots=np.array([[0, 0, -10.0], [0, 0, 1.0]]))
    fd = el.cable_forces(moving, damped)
    assert fd[0, 2] == 0.0
    assert fd[1, 2] == pytest.approx(0.9 * G / 2 + 5.0)


def test_hover_is_an_equilibrium_of_both_robot_models() -> None:
    """A tilted load held by cables carrying f̄ of (8) with t_L = 1.5 N is at rest."""
    R = rotation_zyx(0.3, math.pi / 8, math.pi / 7)
    n = R[:, 0]
    f = 0.9 * G / 2 * np.array([0, 0, 1.0]) + 1.5 * np.array([n, -n])
    for model in ("double_integrator", "attitude_loop"):
        p = el.table1_params(robot_model=model)
        x = el.hover_state(p, np.array([0.3, 0.3, 0.2]), R, f)
        m = np.array(p.robot_masses)[:, None]
        thrust = np.linalg.norm(f + m * G * np.array([0, 0, 1.0]), axis=-1)
        u = el.ElasticInputs(thrust=thrust, direction=x.thrust_dirs)
        d = el.derivative(0.0, x, u, p)
        for a in (d.v_load, d.w_load, d.v_robots, d.thrust_dirs):
            np.testing.assert_allclose(a, 0.0, atol=1e-13)


def _swinging(batch: int = 3) -> tuple[el.ElasticParams, el.ElasticState]:
    p = el.table1_params(load_damping=(0.0, 0.0, 0.0))
    x = el.hover_state(p, np.zeros(3), np.eye(3))
    xs = []
    for k in range(batch):
        xs.append(
            replace(
                x,
                p_load=x.p_load + np.array([0.2 * k, -0.1, 0.05]),
                w_load=np.array([0.5, 0.3 * k, -0.2]),
                rot_load=rotation_zyx(0.1 * k, 0.2, -0.3),
            )
        )
    return p, el.stack_states(xs)


def test_energy_conserved_without_damping_and_rotation_kept() -> None:
    """Robots held still, no damping: the load's energy (kinetic + gravity + cable) is
    conserved by RK4 at dt = 0.01 s (cable modes ≈ 6.7 rad/s): to 1e-7 J over 10 s while the
    cables stay taut (the first two states), to 1e-4 J when one goes slack and snaps taut
    again (the third: the tension's derivative jumps there). R_L stays orthonormal."""
    p, x = _swinging()
    e0 = el.mechanical_energy(x, p)
    u = el.ElasticInputs()
    for _ in range(1000):
        x = el.step(x, u, 0.01, p)
    e1 = el.mechanical_energy(x, p)
    np.testing.assert_allclose(e1[:2], e0[:2], rtol=0, atol=1e-7)
    np.testing.assert_allclose(e1[2], e0[2], rtol=0, atol=1e-4)
    rtr = np.einsum("kji,kjl->kil", x.rot_load, x.rot_load)
    np.testing.assert_allclose(rtr, np.broadcast_to(np.eye(3), rtr.shape), atol=1e-13)
    # with damping B_L the energy only decreases
    pd = replace(p, load_damping=(0.1, 2.0, 2.0))
    _, x = _swinging()
    prev = el.mechanical_energy(x, pd)
    for _ in range(300):
        x = el.step(x, u, 0.01, pd)
        e = el.mechanical_energy(x, pd)
        assert np.all(e <= prev + 1e-10)
        prev = e


def _floor_params() -> el.ElasticParams:
    return el.table1_params(robot_model="attitude_loop", ground=True)


def test_settles_on_the_floor_at_rest() -> None:
    """Dropped from 2 cm with a sideways push, load and vehicles come to rest on the floor:
    penetrations m g / k_g per contact point, cables slack."""
    p = _floor_params()
    x = el.on_floor_state(p, (0.5, -0.2), 0.7)
    x = replace(
        x,
        p_load=x.p_load + np.array([0, 0, 0.02]),
        p_robots=x.p_robots + np.array([0, 0, 0.02]),
        v_load=np.array([0.3, 0.1, 0.0]),
        w_load=np.array([0.0, 0.0, 0.5]),
        v_robots=np.array([[0.2, 0.0, 0.0], [0.0, -0.2, 0.0]]),
    )
    u = el.ElasticInputs(thrust=np.zeros(2))
    for _ in range(3000):
        x = el.step(x, u, 1e-3, p)
    assert np.abs(x.v_load).max() < 1e-6 and np.abs(x.v_robots).max() < 1e-6
    assert np.abs(x.w_load).max() < 1e-6
    np.testing.assert_allclose(x.p_load[2], -0.9 * G / 2 / 1e4, atol=1e-7)
    np.testing.assert_allclose(
        x.p_robots[:, 2], 0.1 - np.array(p.robot_masses) * G / 1e4, atol=1e-7
    )
    np.testing.assert_array_equal(el.cable_forces(x, p), 0.0)
    # friction stopped the slide within a few centimetres
    assert np.linalg.norm(x.p_load[:2] - [0.5, -0.2]) < 0.1


def _lift(thrust: np.ndarray, seconds: float, **changes: object) -> el.ElasticState:
    p = replace(_floor_params(), **changes)
    x = el.on_floor_state(p, robot_offset=0.3)
    u = el.ElasticInputs(thrust=thrust)
    for _ in range(round(seconds / 1e-3)):
        x = el.step(x, u, 1e-3, p)
    return x


def test_stays_on_the_floor_below_weight() -> None:
    m = np.array(el.table1_params().robot_masses)
    x = _lift(0.95 * m * G, 1.0)
    np.testing.assert_allclose(x.p_robots[:, 2], 0.1 - 0.05 * m * G / 1e4, atol=1e-6)
    assert abs(x.p_load[2]) < 1e-3


def test_vehicles_lift_alone_then_the_load() -> None:
    """Thrust between a vehicle's weight and its weight plus half the load's: the vehicles
    rise on taut cables and (with some drag and cable damping to settle) hang there, each
    cable carrying the excess thrust, the floor the rest of the load. Above the total weight
    the load lifts off too."""
    m = np.array(el.table1_params().robot_masses)
    half = 0.9 * G / 2
    x = _lift(m * G + 0.5 * half, 5.0, robot_drag=1.0, cable_damping=(3.0, 3.0))
    assert np.all(x.p_robots[:, 2] > 1.0)
    np.testing.assert_allclose(x.p_load[2], -0.5 * half / 1e4, atol=2e-6)
    p = _floor_params()
    np.testing.assert_allclose(el.cable_forces(x, p)[:, 2], 0.5 * half, atol=0.02)
    x = _lift(1.3 * (m * G + half), 2.5)
    assert x.p_load[2] > 0.5
    assert np.all(x.p_robots[:, 2] > x.p_load[2] + 0.8)


def test_attitude_loop_turns_thrust_direction() -> None:
    """P&D (36): r' = k_θ (r × r_d) × r turns r towards r_d at rate k_θ sin(angle)."""
    p = el.table1_params(robot_model="attitude_loop", attitude_gain=10.0)
    x = el.hover_state(p, np.zeros(3), np.eye(3))
    target = np.array([[math.sin(0.2), 0.0, math.cos(0.2)], [0.0, 0.0, 1.0]])
    d = el.derivative(0.0, x, el.ElasticInputs(thrust=np.zeros(2), direction=target), p)
    np.testing.assert_allclose(d.thrust_dirs[0], [10 * math.sin(0.2), 0, 0], atol=1e-12)
    np.testing.assert_allclose(d.thrust_dirs[1], 0.0, atol=1e-15)


def _random_case(rng: np.random.Generator, trial: int) -> tuple:
    """A state, inputs and parameters off any equilibrium: slack and taut cables, ground
    contact (every other trial), cable damping, drag and load disturbances now and then."""
    ground = trial % 2 == 1
    p = el.table1_params(
        robot_model="attitude_loop",
        ground=ground,
        cable_damping=(0.3, 0.5) if trial % 3 == 0 else (0.0, 0.0),
        robot_drag=0.1 if trial % 4 == 0 else 0.0,
    )
    R = rotation_zyx(*rng.normal(size=3))
    x = el.hover_state(p, rng.normal(size=3) * 0.3, R)
    p_L, p_R = x.p_load, x.p_robots + rng.normal(size=(2, 3)) * 0.2
    if ground:  # the load's ends and the robots' feet near or in the floor
        p_L, p_R = p_L * [1, 1, 0] + [0, 0, -0.01], p_R * [1, 1, 0] + [0, 0, 0.05]
    x = el.ElasticState(
        p_L, rng.normal(size=3), R, rng.normal(size=3), p_R, rng.normal(size=(2, 3)),
        x.thrust_dirs,
    )  # fmt: skip
    disturbed = trial % 5 == 0
    direction = rng.normal(size=(2, 3))
    if trial % 7 == 0:
        direction[1] = 0.0  # no target: r_2 held
    u = el.ElasticInputs(
        thrust=np.abs(rng.normal(size=2)) * 10,
        direction=direction,
        load_force=rng.normal(size=3) if disturbed else np.zeros(3),
        load_torque=rng.normal(size=3) if disturbed else np.zeros(3),
    )
    return x, u, p


# The compiled kernels and their uncompiled selves run the same IEEE operations (no
# fast-math); sqrt is correctly rounded in both. 1e-12 relative leaves room for a C library's
# last bit without hiding a wrong term (those are 1e-3 and larger).
RTOL, ATOL = 1e-12, 1e-14


def test_kernels_equal_their_uncompiled_selves() -> None:
    """The plant's compiled vector field, step and cable forces against the same functions
    run as Python (`sitl.kernels.uncompiled`), over random states with and without ground
    contact, slack and taut cables, both robot models."""
    rng = np.random.default_rng(14)
    derivative = ek.compiled_derivative()
    step, forces = ek.compiled_step(), ek.compiled_cable_forces()
    plain_derivative, plain_step = uncompiled(derivative), uncompiled(step)
    plain_forces = uncompiled(forces)
    for trial in range(60):
        x, u, p = _random_case(rng, trial)
        if trial % 6 == 5:
            p = replace(p, robot_model="double_integrator")
            u = replace(u, acceleration=rng.normal(size=(2, 3)))
        c, xf, uf = el.plant_constants(p), el.to_flat(x), el.inputs_flat(u)
        np.testing.assert_allclose(derivative(xf, uf, c), plain_derivative(xf, uf, c), RTOL, ATOL)
        np.testing.assert_allclose(
            step(xf, uf, uf, uf, 0.01, c), plain_step(xf, uf, uf, uf, 0.01, c), RTOL, ATOL
        )
        np.testing.assert_allclose(forces(xf, c), plain_forces(xf, c), RTOL, ATOL)


def test_the_structured_api_wraps_the_kernels() -> None:
    """`derivative`, `cable_forces` and `step` (held inputs, a batch, inputs as a function
    of the state) are the flat kernels' numbers, state by state."""
    rng = np.random.default_rng(3)
    cases = [_random_case(rng, trial) for trial in (1, 2)]
    p = cases[0][2]
    states = [x for x, _, _ in cases]
    u = cases[0][1]
    c, uf = el.plant_constants(p), el.inputs_flat(u)
    for x in states:
        xf = el.to_flat(x)
        d = el.to_flat(el.derivative(0.0, x, u, p))
        np.testing.assert_array_equal(d, ek.batch_kernels().derivatives(xf[None], uf[None], c)[0])
        f = el.cable_forces(x, p).ravel()
        np.testing.assert_array_equal(f, ek.compiled_cable_forces()(xf, c))
        np.testing.assert_array_equal(
            el.to_flat(el.step(x, u, 0.01, p)), el.step_flat(xf, uf, 0.01, c)
        )
    batch = el.step(el.stack_states(states), u, 0.01, p)
    closed = el.step(el.stack_states(states), lambda t, s: u, 0.01, p)
    for k, x in enumerate(states):
        one = el.step(x, u, 0.01, p)
        for name in ("p_load", "rot_load", "v_robots", "thrust_dirs"):
            np.testing.assert_array_equal(getattr(batch, name)[k], getattr(one, name))
            np.testing.assert_allclose(getattr(closed, name)[k], getattr(one, name), RTOL, ATOL)
    back = el.from_flat(el.to_flat(states[0]))
    for name in ("p_load", "v_load", "rot_load", "w_load", "p_robots", "v_robots"):
        np.testing.assert_array_equal(getattr(back, name), getattr(states[0], name))
