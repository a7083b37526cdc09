"""The law (43) closing the loop on the rigid-cable plant (sitl/model/rigid.py, fully actuated,
exact state): the experiment's mission, and the integral's start-up property of docs/errata.md."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.control.pid_law import EXPERIMENT_GAINS, EXPERIMENT_SATURATION, LawModel, PidLaw
from groundstation.control.setpoints import Target, TransitionLimits, setpoint_at, setpoint_rate_at
from groundstation.signals import SystemState
from sitl.model.rigid import (
    RigidParams,
    compiled_step,
    equilibrium,
    from_flat,
    plant_constants,
    to_flat,
)

M, m, g, L = 1.442, 0.33, 9.81, 1.4
PLANT = RigidParams(g, m, m * 2.0**2 / 12, (M, M), (L, L), (1.0, -1.0))  # 2 m bar: J = 0.11
MODEL = LawModel(g, (M, M), (L, L), (1.0, -1.0), bar_mass=0.0)  # the paper flew m^ = 0
LIMITS = TransitionLimits(max_speed=0.25, max_yaw_rate=0.3, min_duration=2.0)


def run(law: PidLaw, xi0: np.ndarray, targets, duration: float, dt: float = 0.01):
    """RK4 on the plant (`step_flat`) with the law sampled every dt; returns final state, xi,
    and min z."""
    c = plant_constants(PLANT)
    s0, _ = equilibrium(PLANT, np.array(targets[0].position), np.array(targets[0].direction))
    x = np.array(to_flat(s0))
    step = compiled_step()
    st = law.initial_state(xi0)
    z_min = np.inf
    for k in range(round(duration / dt)):
        t = k * dt
        s = from_flat(x)
        z_min = min(z_min, s.p[2])
        state = SystemState(
            t, t, s.p, s.v, s.n, s.omega, s.p_uav, s.v_uav, np.zeros(2), np.zeros((2, 3))
        )
        sp = setpoint_at(t, targets, LIMITS)
        st, out = law.step(st, state, sp, dt, rate=setpoint_rate_at(t, targets, LIMITS))
        u = tuple(out.force.ravel().tolist())
        x = step(x, u, u, u, dt, c)  # RK4 with the force held over the tick, then (1)
    return from_flat(x), st.xi, z_min


def test_experiment_mission_reaches_set_point_with_theorem5_integral():
    """Section X: hover at 0.4 m along y, turn to x, move to (0, 1, 0.5); m^ = 0 and the
    integral started at Theorem 5's value (docs/control.md)."""
    targets = (
        Target(0.0, (0.0, 0.0, 0.4), (0.0, 1.0, 0.0)),
        Target(5.0, None, (1.0, 0.0, 0.0)),
        Target(20.0, (0.0, 1.0, 0.5), None),
    )
    law = PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, MODEL)
    xi_star = law.steady_integral(m)
    s, xi, _ = run(law, xi_star, targets, 60.0)
    np.testing.assert_allclose(s.p, [0.0, 1.0, 0.5], atol=2e-3)
    np.testing.assert_allclose(s.n, [1.0, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(xi, xi_star, rtol=1e-3)  # gamma / k_iz = 2.3038


@pytest.mark.parametrize(
    ("integrand_bound", "converges"), [(None, False), (0.5, True)], ids=["paper", "bounded"]
)
def test_integral_started_at_zero(integrand_bound, converges):
    """Errata, properties: from xi = 0 the paper's law (m^ = 0) lets the bar sink and the
    integral wind up until the height diverges (the clamp only bounds xi). Saturating the
    integrand (same linearisation) lets the same start settle, after sinking 2.1 m (in
    free air: start from steady_integral or lift off from the floor instead)."""
    targets = (Target(0.0, (0.0, 0.0, 0.4), (0.0, 1.0, 0.0)),)
    law = PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, MODEL, integrand_bound=integrand_bound)
    s, xi, z_min = run(law, np.zeros(2), targets, 60.0)
    if converges:
        assert abs(s.p[2] - 0.4) < 0.01
        np.testing.assert_allclose(xi, law.steady_integral(m), rtol=0.02)
        assert z_min == pytest.approx(-1.74, abs=0.05)
    else:
        assert abs(s.p[2] - 0.4) > 1.0 or z_min < -5.0
