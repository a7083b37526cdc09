"""The estimator on real mocap timing: the QTM emulator streams a moving bar and vehicles
over TCP with the default noise, the real qtm-rt client receives them, and the estimator's
velocities are compared with the truth (issue: motion capture)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from groundstation.config import load_config
from groundstation.control.estimator import Estimator, EstimatorParams
from mocap.geometry import quat_from_axis_yaw
from mocap.qualisys import QualisysSource
from sitl.wire.qtm_server import MocapFaults, QtmServer

RADIUS, OMEGA = 0.5, 1.0  # m, rad/s: the bar circles at 0.5 m/s


def _truth(t: float) -> dict:
    c, s = math.cos(OMEGA * t), math.sin(OMEGA * t)
    p = np.array([RADIUS * c, RADIUS * s, 0.4])
    n = np.array([-s, c, 0.0])  # the bar points along its motion: it yaws at OMEGA
    q = quat_from_axis_yaw(n)
    up = np.array([0.0, 0.0, 1.4])
    return {"bar": (p, q), "uav1": (p + n + up, q), "uav2": (p - n + up, q)}


def _velocity(t: float) -> np.ndarray:
    return RADIUS * OMEGA * np.array([-math.sin(OMEGA * t), math.cos(OMEGA * t), 0.0])


@pytest.mark.slow
def test_estimator_velocity_error_at_100_hz_default_noise() -> None:
    config = load_config()
    noise = config.sim.mocap
    faults = MocapFaults(position_noise=noise.position_noise, rotation_noise=noise.angle_noise)
    t0 = time.monotonic()
    server = QtmServer(
        ("bar", "uav1", "uav2"),
        lambda t: _truth(t - t0),
        port=0,
        rate_hz=100.0,
        faults=faults,
        rng=np.random.default_rng(3),
    ).start()
    source = QualisysSource("127.0.0.1", server.port, clock=time.monotonic, clock_offset=0.0)
    est = Estimator(EstimatorParams(attachments=config.system.attachments))
    state = est.initial_state()
    errors, omega_err = [], []
    try:
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:
            frame = source.poll(0.1)
            if frame is None:
                continue
            state, x = est.step(state, frame, frame.receive_time)
            tc = frame.capture_time - t0
            if tc > 1.0 and x.valid:  # after the filter's start-up
                # the estimate is predicted to the loop time (latency compensation)
                errors.append(np.linalg.norm(x.v - _velocity(frame.receive_time - t0)))
                omega_err.append(abs(x.omega[2] - OMEGA))
    finally:
        source.close()
        server.stop()
    rms = float(np.sqrt(np.mean(np.square(errors))))
    print(
        f"estimator velocity RMS error at 100 Hz, {1e3 * noise.position_noise:.1f} mm noise: "
        f"{100 * rms:.2f} cm/s over {len(errors)} frames; yaw rate RMS "
        f"{float(np.sqrt(np.mean(np.square(omega_err)))):.3f} rad/s"
    )
    assert len(errors) > 300
    # docs/control.md: lag + noise prediction about 4.7 cm/s at 100 Hz with 0.5 mm noise
    assert rms < 0.08
