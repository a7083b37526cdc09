"""The saturated PID law (9)-(11), (43) of P&D with the experiment's numbers (Section X)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.pid_law import (
    EXPERIMENT_GAINS,
    EXPERIMENT_SATURATION,
    LawModel,
    PidGains,
    PidLaw,
    bar_shares,
    sat,
    sat_inv,
    sat_slope,
)
from groundstation.control.setpoints import SetpointRate
from groundstation.signals import Setpoint, SystemState

M, m, g, L, D = 1.442, 0.33, 9.81, 1.4, 1.0  # Section X
E3 = np.array([0.0, 0.0, 1.0])


def make_law(bar_mass: float = 0.0, attachments=(D, -D), gains=EXPERIMENT_GAINS) -> PidLaw:
    model = LawModel(g, (M, M), (L, L), attachments, bar_mass)
    return PidLaw(gains, EXPERIMENT_SATURATION, model)


def state_at(p_uav: np.ndarray, v_uav: np.ndarray | None = None, valid: bool = True):
    v = np.zeros((2, 3)) if v_uav is None else v_uav
    nan3 = np.full(3, np.nan)
    return SystemState(
        t=0.0,
        capture_time=0.0,
        p=nan3,
        v=nan3,
        n=nan3,
        omega=nan3,
        p_uav=np.asarray(p_uav, dtype=float),
        v_uav=np.asarray(v, dtype=float),
        yaw_uav=np.zeros(2),
        cable_dirs=np.full((2, 3), np.nan),
        valid=valid,
    )


def yaw_vec(psi: float) -> np.ndarray:
    return np.array([math.cos(psi), math.sin(psi), 0.0])


# -- the saturation function of the Notation ---------------------------------------------


def test_sat_identities():
    x = np.linspace(-50.0, 50.0, 2001)
    for b in (0.5, 1.0, 5.0):
        y = sat(x, b)
        assert np.all(np.abs(y) < b)
        np.testing.assert_allclose(sat_inv(y, b), x, rtol=1e-9, atol=1e-9)
        h = 1e-6
        fd = (sat(x + h, b) - sat(x - h, b)) / (2 * h)
        np.testing.assert_allclose(sat_slope(x, b), fd, rtol=1e-6, atol=1e-9)
        assert sat_slope(0.0, b) == 1.0
        assert np.all(sat_slope(x, b) <= 1.0)  # sup sigma' <= 1 (after Theorem 5)
    assert sat(3.0, 4.0) == pytest.approx(12.0 / 5.0)
    with pytest.raises(ValueError):
        sat_inv(5.0, 5.0)


# -- equilibrium (8)-(9) -------------------------------------------------------------------


@pytest.mark.parametrize("attachments", [(D, -D), (0.6, -1.0)])
def test_equilibrium_force_is_u_star_and_integral_rate_zero(attachments):
    law = make_law(bar_mass=m, attachments=attachments)
    s = bar_shares(attachments)
    # the shares of (9) balance the bar's weight and its moment about the CoM
    assert s.sum() == pytest.approx(1.0)
    assert s @ np.asarray(attachments) == pytest.approx(0.0, abs=1e-15)
    sp = Setpoint(t=0.0, p=np.array([0.3, -0.2, 0.4]), n=yaw_vec(0.7))
    x = state_at(law.vehicle_setpoints(sp))
    st0 = law.initial_state()
    st1, out = law.step(st0, x, sp, dt=0.01)
    u_star = np.array([[0.0, 0.0, (M + s[0] * m) * g], [0.0, 0.0, (M + s[1] * m) * g]])
    np.testing.assert_allclose(out.force, u_star, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(st1.xi, st0.xi)
    if attachments == (D, -D):
        assert out.force[0, 2] == pytest.approx((M + m / 2) * g)  # 15.7647 N
        assert out.force[0, 2] == pytest.approx(15.764670)


# -- Theorem 5 and the PD authority (errata, "properties") --------------------------------


def test_theorem5_steady_integral_experiment_numbers():
    law = make_law(bar_mass=0.0)
    gamma = sat_inv(g * m / (2 * M), 5.0)
    assert g * m / (2 * M) == pytest.approx(1.122503, abs=1e-6)
    assert gamma == pytest.approx(1.151907, abs=1e-6)
    xi = law.steady_integral(m)
    np.testing.assert_allclose(xi, [gamma / 0.5, gamma / 0.5], rtol=1e-12)
    assert xi[0] == pytest.approx(2.303814, abs=1e-6)  # xi_i = gamma / k_iz, positive
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([0.0, 1.0, 0.0]))
    _, out = law.step(law.initial_state(xi), state_at(law.vehicle_setpoints(sp)), sp, 0.01)
    np.testing.assert_allclose(out.force[:, 2], (M + m / 2) * g, rtol=1e-12)
    np.testing.assert_allclose(out.force[:, :2], 0.0, atol=1e-12)


def test_steady_integral_wrong_mass_and_thrust_factor():
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    for m_hat, factor in ((0.2, 1.0), (0.5, 1.0), (0.0, 0.9), (m, 0.85)):
        law = make_law(bar_mass=m_hat)
        xi = law.steady_integral(m, thrust_factor=factor)
        _, out = law.step(law.initial_state(xi), state_at(law.vehicle_setpoints(sp)), sp, 0.0)
        # what the vehicles deliver equals each one's weight plus half the bar's
        np.testing.assert_allclose(factor * out.force[:, 2], (M + m / 2) * g, rtol=1e-12)
    assert make_law(bar_mass=m).steady_integral(m) == pytest.approx([0.0, 0.0], abs=1e-15)
    with pytest.raises(ValueError):  # 2 kg bar: g m / 2M = 6.8 m/s^2 > sigma_iz = 5
        make_law().steady_integral(2.0)


def test_pd_z_authority_below_half_bar_weight():
    law = make_law(bar_mass=0.0)
    authority = M * (1.0 * 0.5 + 1.2 * 0.5)
    assert authority == pytest.approx(1.5862)
    assert m * g / 2 == pytest.approx(1.61865)
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    p = law.vehicle_setpoints(sp) - 1e4 * E3  # far below, falling fast
    v = np.tile(-1e4 * E3, (2, 1))
    _, out = law.step(law.initial_state(), state_at(p, v), sp, 0.0)
    pd_up = out.force[:, 2] - M * g
    np.testing.assert_allclose(pd_up, authority, rtol=1e-6)
    assert np.all(pd_up < authority) and np.all(pd_up < m * g / 2)


def test_theorem5_vertical_mode_eigenvalues():
    """Linearise the symmetric vertical motion (bar and both vehicles rising together,
    (2M + m) z'' = u_1z + u_2z - (2M + m) g, xi' = z* - z) through the law itself: the
    Jacobian's eigenvalues are those of A_z = C3((2M/(2M+m)) (k_iz sigma'(gamma), k_pz, k_dz))
    of Theorem 5's proof."""
    law = make_law(bar_mass=0.0)
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    p_star = law.vehicle_setpoints(sp)
    xi_eq = law.steady_integral(m)[0]

    def field(w: np.ndarray) -> np.ndarray:
        xi, dz, dv = w
        x = state_at(p_star + dz * E3, np.tile(dv * E3, (2, 1)))
        st, out = law.step(law.initial_state(np.array([xi, xi])), x, sp, dt=1.0)
        acc = out.force[:, 2].sum() / (2 * M + m) - g
        return np.array([st.xi[0] - xi, dv, acc])  # dt = 1: the Euler increment is xi'

    w0 = np.array([xi_eq, 0.0, 0.0])
    np.testing.assert_allclose(field(w0), 0.0, atol=1e-12)
    h = 1e-6
    jac = np.column_stack([(field(w0 + h * e) - field(w0 - h * e)) / (2 * h) for e in np.eye(3)])
    a = 2 * M / (2 * M + m)
    gamma = 0.5 * xi_eq
    coeffs = [1.0, a * 1.2, a * 1.0, a * 0.5 * sat_slope(gamma, 5.0)]
    got = np.sort_complex(np.linalg.eigvals(jac))
    want = np.sort_complex(np.roots(coeffs))
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.all(got.real < 0.0)  # the corrected sign is stable (errata on (42)-(43))
    # Theorem 5's condition: k_iz sigma'(gamma) < min(2M/(2M+m), 2d^2M/(J+2d^2M)) k_pz k_dz
    assert 0.5 * sat_slope(gamma, 5.0) < a * 1.0 * 1.2


# -- integral sign, anti-windup, hold ---------------------------------------------------------


def test_integral_sign_and_anti_windup_bound():
    law = make_law(bar_mass=0.0)
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    low = state_at(law.vehicle_setpoints(sp) - 1.0 * E3)  # 1 m below: xi' = +1
    st = law.initial_state()
    st, out0 = law.step(st, low, sp, dt=0.02)
    np.testing.assert_allclose(st.xi, [0.02, 0.02])  # xi' = e3^T(p_i* - p_i) > 0
    _, out1 = law.step(st, low, sp, dt=0.02)
    assert np.all(out1.force[:, 2] > out0.force[:, 2])  # more integral -> more thrust
    bound = 0.95 * 5.0
    peak = 0.0
    for _ in range(5000):  # 100 s saturated: unbounded integration would reach xi = 100
        st, _ = law.step(st, low, sp, dt=0.02)
        peak = max(peak, float(np.max(np.abs(sat(0.5 * st.xi, 5.0)))))
    assert peak <= bound + 1e-12
    np.testing.assert_allclose(sat(0.5 * st.xi, 5.0), bound, rtol=1e-12)
    assert st.xi[0] == pytest.approx(law.xi_max) and law.xi_max == pytest.approx(30.42435, 1e-6)
    # no stored wind-up: the first step with the opposite error integrates back down
    high = state_at(law.vehicle_setpoints(sp) + 0.1 * E3)
    st2, _ = law.step(st, high, sp, dt=0.02)
    np.testing.assert_allclose(st2.xi, law.xi_max - 0.002)
    # the clamp also applies to a requested initial value
    np.testing.assert_allclose(
        law.initial_state(np.array([100.0, -100.0])).xi, [30.42435, -30.42435], rtol=1e-6
    )


def test_integrate_false_and_invalid_state_freeze_xi():
    law = make_law(bar_mass=0.0)
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    low = law.vehicle_setpoints(sp) - 0.3 * E3
    st = law.initial_state(np.array([1.0, 2.0]))
    for _ in range(100):
        st, out = law.step(st, state_at(low), sp, dt=0.01, integrate=False)
    np.testing.assert_array_equal(st.xi, [1.0, 2.0])
    np.testing.assert_array_equal(out.integral, [1.0, 2.0])
    st, _ = law.step(st, state_at(low, valid=False), sp, dt=0.01)
    np.testing.assert_array_equal(st.xi, [1.0, 2.0])
    st, _ = law.step(st, state_at(np.full((2, 3), np.nan)), sp, dt=0.01)
    np.testing.assert_array_equal(st.xi, [1.0, 2.0])
    st, _ = law.step(st, state_at(low), sp, dt=0.01)
    np.testing.assert_allclose(st.xi, [1.003, 2.003])


# -- Remark 1 ---------------------------------------------------------------------------------


def test_remark1_vehicle_setpoints():
    law = make_law()
    sp = Setpoint(t=0.0, p=np.array([0.0, 0.0, 0.4]), n=np.array([0.0, 1.0, 0.0]))  # Sec. X
    np.testing.assert_allclose(law.vehicle_setpoints(sp), [[0, 1, 1.8], [0, -1, 1.8]], atol=1e-15)
    law2 = make_law(attachments=(0.6, -1.0))
    sp2 = Setpoint(t=0.0, p=np.array([0.0, 1.0, 0.5]), n=yaw_vec(math.pi / 4))
    r = math.sqrt(0.5)
    want = [[0.6 * r, 1 + 0.6 * r, 1.9], [-r, 1 - r, 1.9]]
    np.testing.assert_allclose(law2.vehicle_setpoints(sp2), want, atol=1e-15)
    # v_i* = v* + d_i dn*/dt: at p_i* with those velocities the law sees no velocity error
    v, n_dot = np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.0])
    x = state_at(law2.vehicle_setpoints(sp2), np.array([[0.1, 0.12, 0.0], [0.1, -0.2, 0.0]]))
    _, out = law2.step(law2.initial_state(), x, sp2, 0.01, rate=SetpointRate(0.0, v, n_dot))
    np.testing.assert_allclose(out.velocity_error, 0.0, atol=1e-15)


@pytest.mark.parametrize("psi", [0.3, math.pi / 2, 2.5, -2.0])
def test_rotating_n_star_rotates_the_xy_forces(psi):
    """With unequal x/y gains and saturations active, the PD force for n* = yaw(psi) and an
    error rotated by psi is the n* = e1 force rotated by psi."""
    gains = PidGains(kp=(2.9, 1.1, 1.0), kd=(2.4, 0.7, 1.2), ki_z=0.5)
    law = make_law(gains=gains)
    err = np.array([[0.8, -1.7, 0.2], [-2.5, 0.4, -0.1]])
    verr = np.array([[0.3, 1.5, 0.0], [-0.9, -0.2, 0.05]])
    c, s = math.cos(psi), math.sin(psi)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    sp0 = Setpoint(t=0.0, p=np.array([0.2, 0.1, 0.4]), n=np.array([1.0, 0.0, 0.0]))
    sp1 = Setpoint(t=0.0, p=sp0.p, n=yaw_vec(psi))
    x0 = state_at(law.vehicle_setpoints(sp0) + err, verr)
    x1 = state_at(law.vehicle_setpoints(sp1) + err @ rz.T, verr @ rz.T)
    st = law.initial_state()
    _, out0 = law.step(st, x0, sp0, 0.01)
    _, out1 = law.step(st, x1, sp1, 0.01)
    np.testing.assert_allclose(out1.force, out0.force @ rz.T, atol=1e-12)
    # n* = e1: x row uses (kp_x, sigma_px), y row (kp_y, sigma_py), per vehicle mass (10)
    fx = -M * (2.9 * sat(0.8, 1.0) + 2.4 * sat(0.3, 1.0))
    fy = -M * (1.1 * sat(-1.7, 1.0) + 0.7 * sat(1.5, 1.0))
    np.testing.assert_allclose(out0.force[0, :2], [fx, fy], rtol=1e-12)
    np.testing.assert_allclose(out0.position_error, err, atol=1e-12)
    np.testing.assert_allclose(out0.velocity_error, verr, atol=1e-15)
