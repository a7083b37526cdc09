"""Gain certification (groundstation/analysis/stability.py) against P&D Sections V-IX with errata.

Numbers: the paper's experiment (M = 1.442 kg, m = 0.33 kg, l = 1.4 m, d = +-1 m,
J = m 2^2/12 = 0.11 kg m^2, kp = (2.9, 2.9, 1.0), kd = (2.4, 2.4, 1.2), k_iz = 0.5,
sigma_iz = 5, law bar mass 0, k_theta = 6 /s).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.analysis.certificate.analytic import analytic_blocks, analytic_eigenvalues
from groundstation.analysis.certificate.closed_loop import (
    ClosedLoop,
    jacobian,
    numerical_modes,
    simulate,
)
from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.results import MOTIONS, Condition
from groundstation.analysis.certificate.routh import (
    gamma3,
    gamma4,
    gamma5,
    is_hurwitz,
    routh_first_column,
)
from groundstation.analysis.stability import certify
from groundstation.control.pid_law import sat_inv, sat_slope

PAPER = CertInputs()
G, M, m, L, D, J = 9.81, 1.442, 0.33, 1.4, 1.0, 0.11
KT_BOUND = 2.9 / 2.4  # (41)
BLOCK_SIZES = {"z": 3, "theta": 3, "x": 5, "delta": 3, "y": 5, "psi": 5}


def _match(num: np.ndarray, ana: np.ndarray) -> float:
    """Worst relative distance from each analytic eigenvalue to its nearest unused numerical
    one (greedy pairing)."""
    assert len(num) == len(ana)
    left = list(num)
    worst = 0.0
    for a in sorted(ana, key=lambda z: (z.real, z.imag)):
        k = int(np.argmin([abs(x - a) for x in left]))
        worst = max(worst, abs(left.pop(k) - a) / abs(a))
    return worst


def _compare(inp: CertInputs, attitude_loop: bool, integral: bool) -> float:
    loop = ClosedLoop(inp, attitude_loop=attitude_loop, integral=integral)
    modes, _A, _q = numerical_modes(loop)
    ana = analytic_eigenvalues(inp, attitude_loop, integral)
    worst = 0.0
    for motion in MOTIONS:
        num = np.array([md.eigenvalue for md in modes if md.motion == motion])
        worst = max(worst, _match(num, ana[motion]))
    return worst


# --- Section V ------------------------------------------------------------------------------


def test_routh_columns_match_19() -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        p1, p2, p3 = rng.uniform(0.2, 8.0, 3)
        kp, kd = rng.uniform(0.3, 4.0, 2)
        gam = kd * p3 - kp
        np.testing.assert_allclose(
            routh_first_column(gamma3((p1, p2, p3), (kp, kd))), [1, p3, gam, p3 * (p2 + kp)]
        )
        np.testing.assert_allclose(
            routh_first_column(gamma4((p1, p2, 0.0), (kp, kd))),
            [1, kd, p2 + kp, p1 * p2 * kd / (p2 + kp), p1 * kp],
        )
        np.testing.assert_allclose(
            routh_first_column(gamma5((p1, p2, p3), (kp, kd))),
            [1, p3, gam, p3 * (p2 + kp), p1 * p2 * gam / (p2 + kp), p1 * p3 * kp],
        )
        # (20): Gamma_3 and Gamma_5 are Hurwitz iff p3 > kp/kd, and so are their eigenvalues
        for coeffs in (gamma3((p1, p2, p3), (kp, kd)), gamma5((p1, p2, p3), (kp, kd))):
            assert is_hurwitz(coeffs) == (p3 > kp / kd)
            roots = np.roots([1.0, *reversed(coeffs)])
            assert (np.max(roots.real) < 0) == (p3 > kp / kd)


# --- analytic against numerical -------------------------------------------------------------


@pytest.mark.parametrize(
    ("case", "inp", "attitude_loop", "integral"),
    [
        ("(28)-(33) fully actuated PD, law knows m", replace(PAPER, law_bar_mass=m), False, False),
        ("(39)-(40) attitude loop PD, law knows m", replace(PAPER, law_bar_mass=m), True, False),
        (
            "(44)-(45) attitude loop + integral, law knows m",
            replace(PAPER, law_bar_mass=m),
            True,
            True,
        ),
        ("Theorem 5: the paper's law, m^ = 0", PAPER, True, True),
        ("Theorem 5 generalised, m^ = 0.2 kg", replace(PAPER, law_bar_mass=0.2), True, True),
        (
            "PD with a wrong mass (offset equilibrium)",
            replace(PAPER, law_bar_mass=0.3, ki_z=0.0),
            True,
            False,
        ),
    ],
)
def test_paper_config_blocks_match_linearisation(case, inp, attitude_loop, integral) -> None:
    assert _compare(inp, attitude_loop, integral) < 1e-6, case


def test_block_sizes_and_paper_modes() -> None:
    cert = certify(PAPER)
    counts = {k: sum(md.motion == k for md in cert.modes) for k in MOTIONS}
    assert counts == BLOCK_SIZES
    # errata: the bar-yaw mode is lightly damped, about -0.04 +- 4.7j rad/s
    s = cert.slowest
    assert s.motion == "psi"
    assert s.eigenvalue.real == pytest.approx(-0.04196, abs=5e-5)
    assert abs(s.eigenvalue.imag) == pytest.approx(4.6988, abs=5e-4)
    assert s.time_constant == pytest.approx(1 / 0.04196, rel=2e-3)
    assert s.damping == pytest.approx(0.04196 / 4.6990, rel=2e-3)


def test_twenty_random_gain_sets_under_assumption_2() -> None:
    rng = np.random.default_rng(20260613)
    for _ in range(20):
        Mr, mr = rng.uniform(0.8, 2.0), rng.uniform(0.1, 0.6)
        lr, dr = rng.uniform(0.7, 2.0), rng.uniform(0.4, 1.5)
        kp = tuple(rng.uniform(0.5, 4.0, 3))
        kd = tuple(rng.uniform(0.8, 4.0, 3))
        kt = max(kp[0] / kd[0], kp[1] / kd[1]) * rng.uniform(1.1, 4.0)
        yaw = rng.uniform(-math.pi, math.pi)
        inp = CertInputs(
            vehicle_masses=(Mr, Mr),
            cable_lengths=(lr, lr),
            attachments=(dr, -dr),
            bar_inertia=mr * (2 * dr) ** 2 / 12 * rng.uniform(0.8, 1.2),
            attitude_gain=kt,
            true_bar_mass=mr,
            law_bar_mass=float(rng.choice([0.0, mr, rng.uniform(0.0, 1.5 * mr)])),
            kp=kp,
            kd=kd,
            ki_z=rng.uniform(0.1, 0.9) * kp[2] * kd[2],
            p_star=tuple(rng.uniform(-2, 2, 3)),
            n_star=(math.cos(yaw), math.sin(yaw), 0.0),
        )
        assert _compare(inp, True, True) < 1e-6, inp


# --- the paper's conditions -------------------------------------------------------------------


def test_theorem5_numbers_for_the_paper() -> None:
    gamma = sat_inv(G * m / (2 * M), 5.0)
    slope = sat_slope(gamma, 5.0)
    bound = min(2 * M / (2 * M + m), 2 * D * D * M / (J + 2 * D * D * M)) * 1.0 * 1.2 / slope
    cond = {c.name.split(":")[0]: c for c in certify(PAPER).conditions}
    t5 = cond["Theorem 5 integral gain"]
    assert t5.bound == pytest.approx(bound, rel=1e-12)
    assert t5.bound == pytest.approx(1.16364, abs=1e-5)
    assert t5.margin == pytest.approx(t5.bound / 0.5)
    assert cond["(41) attitude inner loop"].bound == pytest.approx(KT_BOUND)
    assert cond["(41) attitude inner loop"].margin == pytest.approx(6.0 / KT_BOUND)
    assert certify(PAPER).xi_star == pytest.approx((gamma / 0.5, gamma / 0.5), rel=1e-9)
    assert gamma / 0.5 == pytest.approx(2.30381, abs=1e-5)


def test_46_when_the_law_knows_the_bar_mass() -> None:
    known = replace(PAPER, law_bar_mass=m)
    bound = min(1.0, 1.0 + (m * D * D - J) / (2 * M * D * D + J)) * 1.0 * 1.2
    assert bound == pytest.approx(1.2)  # min(1, 1.0735)
    for ki, ok in ((0.99 * bound, True), (1.01 * bound, False)):
        cert = certify(replace(known, ki_z=ki))
        c46 = next(c for c in cert.conditions if c.name.startswith("(46)"))
        assert c46.bound == pytest.approx(bound)
        assert c46.passed is ok
        assert cert.passed is ok  # the numerical spectrum agrees


def test_theorem5_extends_to_an_overestimated_mass() -> None:
    # m^ > m: c_z > 1 lets k_iz exceed (46)'s k_pz k_dz, and the spectrum agrees.
    over = replace(PAPER, law_bar_mass=0.6)
    cert = certify(over)
    t5 = next(c for c in cert.conditions if c.name.startswith("Theorem 5 integral gain"))
    assert t5.bound > 1.2
    for ki, ok in ((0.99 * t5.bound, True), (1.01 * t5.bound, False)):
        assert certify(replace(over, ki_z=ki)).passed is ok


@pytest.mark.parametrize(("factor", "ok"), [(0.999, False), (1.001, True)])
def test_41_threshold(factor: float, ok: bool) -> None:
    cert = certify(replace(PAPER, attitude_gain=factor * KT_BOUND))
    c41 = next(c for c in cert.conditions if c.name.startswith("(41)"))
    num = next(c for c in cert.conditions if c.name.startswith("numerical"))
    assert c41.passed is ok
    assert num.passed is ok
    assert cert.passed is ok
    blocks = analytic_blocks(replace(PAPER, attitude_gain=factor * KT_BOUND))
    assert all(is_hurwitz(blocks[k]) is ok for k in ("x", "delta", "y", "psi"))


def test_integral_bound_threshold() -> None:
    t5 = next(c for c in certify(PAPER).conditions if c.name.startswith("Theorem 5 integral g"))
    for ki, ok in ((0.999 * t5.bound, True), (1.001 * t5.bound, False)):
        cert = certify(replace(PAPER, ki_z=ki))
        assert cert.passed is ok
        assert [c.name.startswith("Theorem 5 integral gain") for c in cert.failed] == (
            [] if ok else [True, False]
        )
        num = next(c for c in cert.conditions if c.name.startswith("numerical"))
        assert num.passed is ok
        if not ok:
            assert cert.slowest.motion == "z"


def test_integral_authority() -> None:
    # sigma_iz too small to carry the bar (Theorem 5's sigma_iz > g m/2M, with the clamp)
    need = G * m / (2 * M)
    cert = certify(replace(PAPER, sat_iz=need / 0.95 * 0.99))
    assert not cert.passed
    assert cert.failed[0].name.startswith("Theorem 5 integral authority")
    assert cert.failed[0].bound == pytest.approx(need)


def test_pd_alone_cannot_hold_the_bar() -> None:
    # errata: with m^ = 0 and no integral, k_pz sigma_pz = 0.5 < g m/2M = 1.12: no equilibrium
    cert = certify(replace(PAPER, ki_z=0.0))
    names = [c.name for c in cert.failed]
    assert any(n.startswith("PD hold") for n in names)
    assert any(n.startswith("numerical: equilibrium") for n in names)


def test_outside_assumption_2_certifies_numerically() -> None:
    inp = replace(PAPER, vehicle_masses=(1.442, 1.6), attachments=(1.0, -0.8))
    cert = certify(inp)
    assert not cert.analytic
    assert any("Assumption 2" in n for n in cert.notes)
    assert [c.name.split(":")[0] for c in cert.conditions] == ["numerical"]
    assert cert.passed
    counts = {k: sum(md.motion == k for md in cert.modes) for k in MOTIONS}
    assert counts == BLOCK_SIZES
    with pytest.raises(ValueError, match="Assumption 2"):
        analytic_blocks(inp)
    # unequal steady integrals: vehicle 2 (d = -0.8, nearer the centre) carries more
    assert cert.xi_star[1] > cert.xi_star[0]
    # continuity: a nearly symmetric system's spectrum is close to the analytic one
    near = replace(PAPER, vehicle_masses=(1.442, 1.443))
    ana = np.concatenate(list(analytic_eigenvalues(PAPER).values()))
    num = np.array([md.eigenvalue for md in certify(near).modes])
    assert _match(num, ana) < 1e-2


def test_condition_margins() -> None:
    c = Condition.make("a", 3.0, 2.0, "lower")
    assert c.passed and c.margin == pytest.approx(1.5)
    c = Condition.make("b", 3.0, 2.0, "upper")
    assert not c.passed and c.margin == pytest.approx(2 / 3)
    assert Condition.make("c", 1.0, 0.0, "lower").margin is None


# --- the linearisation machinery --------------------------------------------------------------


def test_chart_is_exact_and_jacobian_accurate() -> None:
    loop = ClosedLoop(PAPER)
    q = loop.equilibrium()
    rng = np.random.default_rng(3)
    q1 = q + 0.05 * rng.standard_normal(q.size)
    state, r, xi = loop.to_state(q1)
    np.testing.assert_allclose(loop.to_minimal(state, r, xi), q1, atol=1e-14)
    d, ell = np.array(PAPER.attachments), np.array(PAPER.cable_lengths)
    rel = state.p_uav - (state.p + d[:, None] * state.n)
    vel = state.v_uav - (state.v + d[:, None] * np.cross(state.omega, state.n))
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), ell, rtol=1e-14)
    np.testing.assert_allclose(np.einsum("ij,ij->i", rel, vel), 0.0, atol=1e-14)
    assert abs(state.n @ state.omega) < 1e-15 and abs(state.n @ state.n - 1) < 1e-15
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, rtol=1e-15)
    # Richardson central differences on a known field
    f = lambda x: np.array([np.sin(x[0]) * x[1], np.exp(x[1]) / (1 + x[0] ** 2)])  # noqa: E731
    x0 = np.array([0.3, -0.7])
    exact = np.array(
        [
            [np.cos(0.3) * -0.7, np.sin(0.3)],
            [-2 * 0.3 * np.exp(-0.7) / (1 + 0.09) ** 2, np.exp(-0.7) / 1.09],
        ]
    )
    np.testing.assert_allclose(jacobian(f, x0), exact, atol=1e-11)


# --- nonlinear simulation confirms -------------------------------------------------------------


def _slowest_motion_mode(loop: ClosedLoop, q: np.ndarray, motion: str):
    A = jacobian(loop.rate, q)
    lam, V = np.linalg.eig(A)
    T, groups = loop.motion_transform()
    share = [
        np.linalg.norm((T @ V[:, k])[groups[motion]]) / np.linalg.norm(T @ V[:, k])
        for k in range(len(lam))
    ]
    k = max((k for k in range(len(lam)) if share[k] > 0.9), key=lambda k: lam[k].real)
    return lam[k], V[:, k], np.linalg.inv(V)[k]


@pytest.mark.parametrize("factor", [1.05, 0.95])
def test_41_simulated_rate_matches_linearisation(factor: float) -> None:
    """Near (41) the slowest x mode's amplitude in the nonlinear simulation decays (above)
    or grows (below) at the predicted rate."""
    loop = ClosedLoop(replace(PAPER, attitude_gain=factor * KT_BOUND))
    q = loop.equilibrium()
    lam, v, w = _slowest_motion_mode(loop, q, "x")
    assert bool(lam.real < 0) is (factor > 1)
    ts, qs = simulate(loop, q + 1e-4 * np.real(v) / np.max(np.abs(v)), 30.0, 0.02, every=50)
    rate = np.polyfit(ts, np.log(np.abs((qs - q) @ w)), 1)[0]
    assert rate == pytest.approx(lam.real, rel=1e-3)


@pytest.mark.slow
def test_41_nonlinear_converges_above_diverges_well_below() -> None:
    dq = np.zeros(24)
    dq[0] = dq[1] = 0.05  # bar 5 cm off in x and y (set-point frame)
    out = {}
    for factor in (1.1, 0.5):
        loop = ClosedLoop(replace(PAPER, attitude_gain=factor * KT_BOUND))
        q = loop.equilibrium()
        ts, qs = simulate(loop, q + dq, 60.0, 0.02)
        err = np.max(np.abs(qs[:, :2] - q[:2]), axis=1)
        out[factor] = (err[ts < 10].max(), err[ts > ts[-1] - 10].max())
    first, last = out[1.1]
    assert last < 0.4 * first  # just above: converges (slowly: decay 0.0045 /s)
    first, last = out[0.5]
    assert last > 20 * 0.05  # well below: diverges


@pytest.mark.slow
def test_integral_bound_nonlinear() -> None:
    t5 = next(c for c in certify(PAPER).conditions if c.name.startswith("Theorem 5 integral g"))
    out = {}
    for factor in (0.8, 1.3):
        loop = ClosedLoop(replace(PAPER, ki_z=factor * t5.bound))
        q = loop.equilibrium()
        dq = np.zeros(24)
        dq[2] = 0.02  # bar 2 cm high
        ts, qs = simulate(loop, q + dq, 50.0, 0.02)
        err = np.abs(qs[:, 2] - q[2])
        out[factor] = (err[ts < 10].max(), err[ts > ts[-1] - 10].max())
    assert out[0.8][1] < 0.3 * out[0.8][0]
    assert out[1.3][1] > 5 * out[1.3][0]


@pytest.mark.parametrize("law_mass", [0.0, 0.15])
def test_steady_integral_matches_simulation(law_mass: float) -> None:
    """Theorem 5's xi* = gamma/k_iz, gamma = sigma^-1(g (m - m^)/(2M + m^)), is where the
    simulated integral settles, started 20 % short with the bar hanging at the set-point."""
    inp = replace(PAPER, law_bar_mass=law_mass)
    gamma = sat_inv(G * (m - law_mass) / (2 * M + law_mass), 5.0)
    loop = ClosedLoop(inp)
    q = loop.equilibrium()
    q0 = q.copy()
    q0[-2:] = 0.8 * gamma / 0.5
    _ts, qs = simulate(loop, q0, 60.0, 0.02)
    np.testing.assert_allclose(qs[-1, -2:], gamma / 0.5, rtol=1e-4)
    assert abs(qs[-1, 2] - q[2]) < 1e-5  # the bar is back at p*_z


@pytest.mark.slow
def test_steady_integral_in_the_full_simulation() -> None:
    """Through the whole stack (estimator, law, actuation to PWM, STABILIZE, thrust curve) the
    integral started at a 0.25 kg bar's value settles at Theorem 5's gamma/k_iz for the true
    0.33 kg bar (no drain, no noise); PWM steps of 1 us leave ~0.1 %."""
    from groundstation.config import load_config, load_mission
    from groundstation.sim.rigid import run_simulation

    config = load_config(
        None,
        [
            "sim.battery.thrust_loss_per_minute=0.0",
            "sim.mocap.position_noise=0.0",
            "sim.mocap.angle_noise=0.0",
            "controller.integral_init_bar_mass=0.25",
        ],
    )
    result = run_simulation(config, load_mission(config.mission_path()), duration=60.0)
    gamma = sat_inv(G * m / (2 * M), 5.0)
    np.testing.assert_allclose(result.final_integral, gamma / 0.5, rtol=3e-3)
    assert certify(PAPER).xi_star == pytest.approx((gamma / 0.5,) * 2)
