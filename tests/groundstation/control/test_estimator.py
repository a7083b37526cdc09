"""The estimator on synthetic mocap frames: velocities, bar attitude and rate, cables,
latency compensation and lost bodies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.estimator import Estimator, EstimatorParams, alpha_beta_gains
from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import matrix_to_quat, quat_from_axis_yaw, quat_to_matrix

D = (1.0, -1.0)
NAMES = ("bar", "uav1", "uav2")
QI = np.array([0.0, 0.0, 0.0, 1.0])

# sinusoids per body and axis: amplitude (m), angular frequency (rad/s), phase
AMP = np.array([[0.3, 0.2, 0.1], [0.4, 0.3, 0.15], [0.25, 0.35, 0.1]])
OMEGA = np.array([[1.5, 2.0, 2.6], [2.2, 1.8, 3.0], [1.2, 2.4, 2.8]])
PHASE = np.array([[0.0, 1.0, 2.0], [0.5, 1.5, 2.5], [0.3, 0.9, 1.7]])
CENTRE = np.array([[0.0, 0.0, 0.4], [1.0, 0.0, 1.8], [-1.0, 0.0, 1.8]])


def truth(t: float) -> tuple[np.ndarray, np.ndarray]:
    pos = CENTRE + AMP * np.sin(OMEGA * t + PHASE)
    vel = AMP * OMEGA * np.cos(OMEGA * t + PHASE)
    return pos, vel


def frame(k: int, tc: float, positions, quats, lost=()) -> PoseFrame:
    bodies = []
    for name, p, q in zip(NAMES, positions, quats, strict=True):
        if name in lost:
            bodies.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), valid=False))
        else:
            bodies.append(BodyPose(name, np.asarray(p, float), np.asarray(q, float)))
    return PoseFrame(frame_number=k, capture_time=tc, receive_time=tc, bodies=tuple(bodies))


def sample_times(rate: float, duration: float, jitter: float, rng) -> np.ndarray:
    k = np.arange(int(duration * rate))
    return k / rate + rng.uniform(-jitter, jitter, size=k.size)


def alpha_beta_velocity_noise(sigma: float, dt: float, cutoff: float) -> float:
    """Steady-state std of the alpha-beta velocity for white position noise (uniform dt)."""
    a, b = alpha_beta_gains(dt, cutoff)
    return sigma / dt * math.sqrt(2 * b * b / (a * (4 - 2 * a - b)))


@pytest.mark.parametrize("rate", [100.0, 250.0])
def test_velocity_rms_error_on_noisy_jittery_sinusoids(rate):
    """Bound: the filter's two error sources added in quadrature, with 25 % margin.
    Lag: v^/v = w^2/(s+w)^2, so per axis |1 - H(j Omega)| A Omega / sqrt 2 (RMS).
    Noise: the alpha-beta steady-state formula for sigma = 0.5 mm at the mean dt."""
    cutoff = 15.0
    est = Estimator(EstimatorParams(attachments=D, velocity_cutoff_hz=cutoff))
    rng = np.random.default_rng(7)
    sigma = 0.5e-3
    ts = sample_times(rate, 20.0, 1e-3, rng)
    st = est.initial_state()
    errs = []
    for k, tc in enumerate(ts):
        pos, vel = truth(tc)
        noisy = pos + rng.normal(0.0, sigma, size=pos.shape)
        st, out = est.step(st, frame(k, tc, noisy, [QI, QI, QI]), t=tc)
        if tc > 2.0:  # after the start-up transient (time constant 1/w = 11 ms)
            errs.append(np.vstack((out.v, out.v_uav)) - vel)
    errs = np.array(errs)  # (N, 3 bodies, 3 axes)
    rms = math.sqrt(np.mean(np.sum(errs**2, axis=2)))  # RMS of the velocity-vector error
    w = 2 * math.pi * cutoff
    h = w**2 / (1j * OMEGA + w) ** 2
    lag_ms = np.mean(np.sum((np.abs(1 - h) * AMP * OMEGA) ** 2 / 2, axis=1))
    noise_ms = 3 * alpha_beta_velocity_noise(sigma, 1 / rate, cutoff) ** 2
    predicted = math.sqrt(lag_ms + noise_ms)
    assert rms < 1.25 * predicted
    assert rms > 0.75 * predicted  # the filter is the one documented, not a slower one
    # and far better than raw differencing, sqrt(3) sqrt(2) sigma / dt
    assert rms < 0.5 * math.sqrt(6) * sigma * rate
    # the numbers: lag 3.1 cm/s; noise 2.1 (100 Hz) / 1.4 (250 Hz) cm/s per axis; in all
    # 4.7 cm/s at 100 Hz and 4.0 cm/s at 250 Hz (measured 4.4 and 3.8)
    assert predicted == pytest.approx({100.0: 0.0473, 250.0: 0.0396}[rate], abs=5e-4)


def bar_pose(t: float, yaw_rate: float, pitch_amp: float, pitch_rate: float):
    """Bar attitude n(t) = (cos th cos psi, cos th sin psi, sin th) and its omega = n x n'."""
    psi, th = yaw_rate * t, pitch_amp * math.sin(pitch_rate * t)
    dpsi, dth = yaw_rate, pitch_amp * pitch_rate * math.cos(pitch_rate * t)
    n = np.array([math.cos(th) * math.cos(psi), math.cos(th) * math.sin(psi), math.sin(th)])
    n_dot = np.array(
        [
            -math.sin(th) * dth * math.cos(psi) - math.cos(th) * math.sin(psi) * dpsi,
            -math.sin(th) * dth * math.sin(psi) + math.cos(th) * math.cos(psi) * dpsi,
            math.cos(th) * dth,
        ]
    )
    return n, np.cross(n, n_dot)


@pytest.mark.parametrize("axis", ["x", "-y", "z"])
def test_bar_attitude_and_angular_velocity_on_a_rotating_bar(axis):
    """Noise-free rotating bar (yaw 0.8 rad/s, pitch 0.3 sin(2 t)) carried on body `axis`."""
    est = Estimator(EstimatorParams(attachments=D, bar_axis=axis, velocity_cutoff_hz=15.0))
    # body frame whose `axis` is the bar: columns map body axes to world
    perm = {
        "x": np.eye(3),
        "-y": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]),
        "z": np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0.0]]),
    }[axis]
    st = est.initial_state()
    worst_n, worst_w = 0.0, 0.0
    for k in range(1500):
        t = k / 200.0
        n, w = bar_pose(t, 0.8, 0.3, 2.0)
        r_bar = quat_to_matrix(quat_from_axis_yaw(n)) @ perm  # maps body `axis` to n
        q = matrix_to_quat(r_bar)
        p_uav = [np.array([0.0, 0.0, 0.4]) + d * n + 1.4 * np.array([0, 0, 1.0]) for d in D]
        st, out = est.step(st, frame(k, t, [np.array([0, 0, 0.4]), *p_uav], [q, QI, QI]), t=t)
        assert abs(float(out.n @ out.omega)) < 1e-12  # n^T omega = 0
        if t > 1.0:
            worst_n = max(worst_n, float(np.linalg.norm(out.n - n)))
            worst_w = max(worst_w, float(np.linalg.norm(out.omega - w)))
    assert worst_n < 1e-3
    # lag of the rate: about |n''| 2/w = 1.8 rad/s^2 * 21 ms = 0.04 rad/s at most
    assert worst_w < 0.05


def test_cable_directions_exact_on_noise_free_data():
    rng = np.random.default_rng(3)
    d = (0.7, -1.2)
    est = Estimator(EstimatorParams(attachments=d))
    for _ in range(5):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        c = rng.normal(size=(2, 3)) + np.array([0, 0, 3.0])
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        p = rng.normal(size=3)
        p_uav = [p + d[i] * n + 1.4 * c[i] for i in range(2)]
        q = quat_from_axis_yaw(n)
        q1 = quat_from_axis_yaw(np.array([math.cos(2.8), math.sin(2.8), 0.1]))
        st = est.initial_state()
        for k in range(3):
            st, out = est.step(st, frame(k, 0.01 * k, [p, *p_uav], [q, q1, QI]), t=0.01 * k)
        np.testing.assert_allclose(out.yaw_uav, [2.8, 0.0], atol=1e-12)
        np.testing.assert_allclose(out.cable_dirs, c, atol=1e-12)
        np.testing.assert_allclose(out.n, n, atol=1e-12)
        assert out.valid
    # a translating system (constant velocity): exact once the filter has converged
    vel = np.array([0.3, -0.2, 0.1])
    st = est.initial_state()
    for k in range(400):
        t = k / 200
        st, out = est.step(
            st, frame(k, t, [p + vel * t, *(pu + vel * t for pu in p_uav)], [q, QI, QI]), t=t
        )
    np.testing.assert_allclose(out.cable_dirs, c, atol=1e-9)
    np.testing.assert_allclose(out.v_uav, [vel, vel], atol=1e-9)


def test_latency_compensation_reduces_position_error():
    """Frames reach the loop 25 ms after exposure; the body moves at 1 m/s."""
    results = {}
    for comp in (True, False):
        est = Estimator(EstimatorParams(attachments=D, latency_compensation=comp))
        rng = np.random.default_rng(11)
        st = est.initial_state()
        errs = []
        for k, tc in enumerate(sample_times(100.0, 5.0, 1e-3, rng)):
            pos = CENTRE + np.array([1.0, 0.5, 0.0]) * tc  # |v| = 1.118 m/s
            noisy = pos + rng.normal(0.0, 0.5e-3, size=pos.shape)
            t_now = tc + 0.025
            st, out = est.step(st, frame(k, tc, noisy, [QI, QI, QI]), t=t_now)
            if tc > 1.0:
                true_now = CENTRE + np.array([1.0, 0.5, 0.0]) * t_now
                errs.append(np.linalg.norm(np.vstack((out.p, out.p_uav)) - true_now, axis=1))
        results[comp] = float(np.sqrt(np.mean(np.square(errs))))
    assert results[False] == pytest.approx(0.025 * math.hypot(1.0, 0.5), rel=0.02)  # 28 mm
    # what is left is noise: 0.5 mm per axis (sqrt 3 -> 0.87 mm) plus the velocity noise
    # (2 cm/s per axis) times 25 ms: about 1.6 mm
    assert results[True] < 2.5e-3
    assert results[True] < 0.1 * results[False]


def test_brief_body_loss_keeps_state_valid_then_recovers():
    est = Estimator(EstimatorParams(attachments=D, max_gap=0.5))
    rng = np.random.default_rng(5)
    st = est.initial_state()
    st, out = est.step(st, frame(0, 0.0, truth(0.0)[0], [QI, QI, None], lost=("uav2",)), t=0.0)
    assert not out.valid  # uav2 never seen yet
    held = None
    worst_after = 0.0
    for k, tc in enumerate(sample_times(200.0, 8.0, 1e-3, rng)[1:], start=1):
        pos, vel = truth(tc)
        noisy = pos + rng.normal(0.0, 0.5e-3, size=pos.shape)
        lost = ("uav1",) if 3.0 <= tc < 3.2 else ()
        st, out = est.step(st, frame(k, tc, noisy, [QI, QI, QI], lost=lost), t=tc)
        if tc > 0.1:
            assert out.valid
        if lost:
            if held is None:
                held = out.p_uav[0].copy()
            np.testing.assert_array_equal(out.p_uav[0], held)  # keeps the last estimate
            assert np.all(np.isfinite(out.v_uav))
        if tc > 3.5:  # recovered: back to the noisy-sinusoid accuracy of the first test
            worst_after = max(worst_after, float(np.linalg.norm(out.v_uav[0] - vel[1])))
            assert np.linalg.norm(out.p_uav[0] - pos[1]) < 3e-3
    assert held is not None
    assert worst_after < 0.1


def test_long_loss_invalidates_then_recovers():
    est = Estimator(EstimatorParams(attachments=D, max_gap=0.505))
    st = est.initial_state()
    flags = []
    for k in range(600):
        t = k / 100
        lost = ("bar",) if 2.0 <= t < 3.0 else ()
        st, out = est.step(st, frame(k, t, truth(t)[0], [QI, QI, QI], lost=lost), t=t)
        flags.append((t, out.valid))
    invalid = [t for t, v in flags if not v]
    assert invalid[0] == pytest.approx(2.50)  # last sight 1.99 s, 0.51 s > max_gap
    assert invalid[-1] == pytest.approx(2.99)
    assert flags[-1][1]
