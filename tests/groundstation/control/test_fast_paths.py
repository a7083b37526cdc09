"""The fast simulation's plain-float paths against their matrix forms (docs/sim-speed.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.actuation import Actuation, force_to_channels, throttle_to_pwm
from groundstation.control.pid_law import (
    EXPERIMENT_GAINS,
    EXPERIMENT_SATURATION,
    LawModel,
    PidGains,
    PidLaw,
    bar_shares,
    sat,
    setpoint_frame,
)
from groundstation.control.setpoints import SetpointRate
from groundstation.signals import Setpoint, SystemState
from mocap.geometry import quat_axis, quat_to_matrix
from sitl.model.arducopter import (
    BatteryParams,
    default_arducopter_params,
    pilot_desired_throttle,
    throttle_control_in,
)
from sitl.model.rigid import RigidParams, equilibrium, to_flat
from sitl.world.rigid_world import World, WorldParams

MODEL = LawModel(9.81, (1.442, 1.442), (1.4, 1.4), (1.0, -1.0), 0.2)


def _matrix_law(law: PidLaw, xi, x: SystemState, sp: Setpoint, rate: SetpointRate):
    """(10)-(11), (43) in the matrix form of Remark 1: e = R^T (p_i - p_i*), u = R u^pd."""
    R = setpoint_frame(sp.n)
    d, l_ = np.asarray(MODEL.attachments), np.asarray(MODEL.cable_lengths)
    e3 = np.array([0.0, 0.0, 1.0])
    p_star = sp.p + d[:, None] * R[:, 0] + l_[:, None] * e3  # Remark 1, (8)
    v_star = rate.v + d[:, None] * rate.n_dot
    e, f = (x.p_uav - p_star) @ R, (x.v_uav - v_star) @ R
    m = np.asarray(MODEL.vehicle_masses)
    mz = m + bar_shares(MODEL.attachments) * MODEL.bar_mass  # m_i + s_i m^ of (9)
    scale = np.column_stack((m, m, mz))
    kp, kd = np.asarray(EXPERIMENT_GAINS.kp), np.asarray(EXPERIMENT_GAINS.kd)
    sp_, sd_ = np.asarray(EXPERIMENT_SATURATION.p), np.asarray(EXPERIMENT_SATURATION.d)
    pd = (-scale * (kp * sat(e, sp_) + kd * sat(f, sd_))) @ R.T
    lift = mz * sat(EXPERIMENT_GAINS.ki_z * xi, EXPERIMENT_SATURATION.i_z)
    return (mz * MODEL.gravity)[:, None] * e3 + pd + lift[:, None] * e3  # u* of (9) + ...


def test_pid_step_equals_the_matrix_form_of_remark_1() -> None:
    law = PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, MODEL)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(200):
        yaw = rng.uniform(-math.pi, math.pi)
        sp = Setpoint(0.0, rng.normal(size=3), 1.7 * np.array([math.cos(yaw), math.sin(yaw), 0]))
        x = SystemState(
            0.0, 0.0, *rng.normal(size=(4, 3)), rng.normal(size=(2, 3)),
            rng.normal(size=(2, 3)), rng.normal(size=2), rng.normal(size=(2, 3)),
        )  # fmt: skip
        rate = SetpointRate(0.0, rng.normal(size=3), rng.normal(size=3))
        xi = rng.uniform(-2.0, 2.0, size=2)
        _, out = law.step(law.initial_state(xi), x, sp, 0.01, rate=rate)
        ref = _matrix_law(law, np.clip(xi, -law.xi_max, law.xi_max), x, sp, rate)
        worst = max(worst, float(np.max(np.abs(out.force - ref))))
    assert worst < 1e-12


def test_quat_axis_is_a_column_of_the_rotation_matrix() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        m = quat_to_matrix(q)
        for k in range(3):
            assert quat_axis(q.tolist(), k) == pytest.approx(m[:, k], abs=1e-15)
            assert quat_axis(q.tolist(), k, -1.0) == pytest.approx(-m[:, k], abs=1e-15)
    with pytest.raises(ValueError):
        quat_axis((0.0, 0.0, 0.0, 1.0), 3)


@pytest.mark.parametrize("hover", [0.2, 0.5, 0.65])
def test_throttle_pwm_is_the_nearest_of_all_pwms(hover: float) -> None:
    """Newton's inverse expo plus the local search finds the globally best PWM (up to ties)."""
    params = default_arducopter_params(32.0, hover)
    ch = params.throttle
    table = {
        r: pilot_desired_throttle(throttle_control_in(r, ch), params)
        for r in range(ch.min, ch.max + 1)
    }
    for p in np.linspace(0.001, 1.0, 997):
        pwm = throttle_to_pwm(float(p), params)
        best = min(abs(v - p) for v in table.values())
        assert abs(table[pwm] - p) == pytest.approx(best, abs=1e-15)


def test_actuation_tables_give_force_to_channels_exactly() -> None:
    params = default_arducopter_params(30.0, 0.42)
    act = Actuation([params, params])
    rng = np.random.default_rng(9)
    for _ in range(300):
        f = rng.normal(size=(2, 3)) * [4.0, 4.0, 6.0] + [0.0, 0.0, 14.0]
        h = rng.uniform(-math.pi, math.pi, size=2)
        cmds = act.command(0.0, f, h)
        for i in (0, 1):
            assert cmds[i].channels == force_to_channels(f[i], float(h[i]), params)


def test_world_state_floats_are_the_flat_state() -> None:
    rigid = RigidParams(9.81, 0.33, 0.11, (1.442, 1.442), (1.4, 1.4), (1.0, -1.0))
    v = default_arducopter_params(32.0, 0.5)
    params = WorldParams(rigid, (v, v), BatteryParams(0.02, 12.6, 10.5, 12.0), 6.0, (0, 0), 0.01)
    world = World.airborne(params, np.array([0.0, 0.0, 0.4]), np.array([0.0, 1.0, 0.0]))
    world.set_rc(0, (1530, 1480, 1560, 1500))
    world.advance(0.37)
    assert world.state_floats() == tuple(to_flat(world.state))
    state, _ = equilibrium(rigid, np.array([0.0, 0.0, 0.4]), np.array([0.0, 1.0, 0.0]))
    assert len(world.state_floats()) == len(to_flat(state)) == 24


def test_yaw_damping_equals_its_matrix_form() -> None:
    """The bar-yaw damping beyond P&D: u_i^psi = k_psi m_i sigma(d_i e3^T(omega - omega*),
    sigma_dy) S(e3) n on top of the law's matrix form; k_psi = 0 is the paper's law exactly."""
    gains = PidGains(EXPERIMENT_GAINS.kp, EXPERIMENT_GAINS.kd, EXPERIMENT_GAINS.ki_z, k_psi=0.8)
    law = PidLaw(gains, EXPERIMENT_SATURATION, MODEL)
    paper = PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, MODEL)
    rng = np.random.default_rng(17)
    m, d = np.asarray(MODEL.vehicle_masses), np.asarray(MODEL.attachments)
    e3 = np.array([0.0, 0.0, 1.0])
    worst = 0.0
    for _ in range(200):
        yaw = rng.uniform(-math.pi, math.pi)
        sp = Setpoint(0.0, rng.normal(size=3), 1.7 * np.array([math.cos(yaw), math.sin(yaw), 0]))
        n = rng.normal(size=3)
        x = SystemState(
            0.0, 0.0, rng.normal(size=3), rng.normal(size=3), n / np.linalg.norm(n),
            rng.normal(size=3), rng.normal(size=(2, 3)), rng.normal(size=(2, 3)),
            rng.normal(size=2), rng.normal(size=(2, 3)),
        )  # fmt: skip
        rate = SetpointRate(0.0, rng.normal(size=3), rng.normal(size=3)) if _ % 2 else None
        xi = rng.uniform(-2.0, 2.0, size=2)
        _, out = law.step(law.initial_state(xi), x, sp, 0.01, rate=rate)
        _, ref = paper.step(paper.initial_state(xi), x, sp, 0.01, rate=rate)
        ns = setpoint_frame(sp.n)[:, 0]
        w_star = 0.0 if rate is None else float(np.cross(ns, rate.n_dot) @ e3)
        w = float(x.omega @ e3) - w_star
        term = (0.8 * m * sat(d * w, EXPERIMENT_SATURATION.d[1]))[:, None] * np.cross(e3, x.n)
        worst = max(worst, float(np.max(np.abs(out.force - (ref.force + term)))))
    assert worst < 1e-12
