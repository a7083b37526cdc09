"""The failsafe machine's per-tick limit checks in their plain-float form against the array
form they replaced (`np.any(p < lo) or np.any(p > hi)`, the cable and pitch angles): every
face of the geofence for every body, the boundary itself, NaN, and the reasons' text."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.config import load_config
from groundstation.flight.failsafe import FailsafeMachine
from groundstation.signals import Setpoint, SystemState
from mocap.frames import BodyPose, PoseFrame

LIMITS = load_config().supervisor
SP = Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
FRAME = PoseFrame(
    0,
    0.0,
    0.0,
    tuple(BodyPose(n, np.zeros(3), np.array([0, 0, 0, 1.0])) for n in ("bar", "uav1", "uav2")),
)


def _state(p: np.ndarray, p_uav: np.ndarray, cables: np.ndarray, n: np.ndarray) -> SystemState:
    z = np.zeros(3)
    return SystemState(0.0, 0.0, p, z, n, z, p_uav, np.zeros((2, 3)), np.zeros(2), cables)


def _array_reasons(x: SystemState, airborne_height: float) -> list[str]:
    """The checks as the array code wrote them."""
    lim, out = LIMITS, []
    airborne = float(x.p[2]) > airborne_height
    lo, hi = np.asarray(lim.geofence_min), np.asarray(lim.geofence_max)
    for name, p in (("bar", x.p), ("uav1", x.p_uav[0]), ("uav2", x.p_uav[1])):
        if np.any(p < lo) or np.any(p > hi):
            out.append(f"geofence: {name} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})")
    for i, c in enumerate(x.cable_dirs if airborne else ()):
        angle = math.acos(max(-1.0, min(1.0, float(c[2]))))
        if angle > lim.max_cable_angle:
            out.append(f"cable {i + 1} angle {math.degrees(angle):.0f} deg")
    pitch = math.asin(max(-1.0, min(1.0, float(x.n[2]))))
    if airborne and abs(pitch) > lim.max_bar_pitch:
        out.append(f"bar pitch {math.degrees(pitch):.0f} deg")
    return out


def _reasons(x: SystemState) -> list[str]:
    sup = FailsafeMachine(LIMITS)
    verdict = sup.step(0.0, FRAME, x, SP, {})
    return verdict.events[0].reason.split("; ") if verdict.events else []


def _inside() -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.0, 0.0, 1.0]), np.array([[0.0, 1.0, 2.4], [0.0, -1.0, 2.4]])


@pytest.mark.parametrize("body", [0, 1, 2])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("side", ["min", "max"])
def test_every_geofence_face_of_every_body(body: int, axis: int, side: str) -> None:
    bound = (LIMITS.geofence_min if side == "min" else LIMITS.geofence_max)[axis]
    beyond = bound - 0.01 if side == "min" else bound + 0.01
    up = np.array([[0.0, 0.0, 1.0]] * 2)
    n = np.array([1.0, 0.0, 0.0])
    for value, fires in ((beyond, True), (bound, False), (math.nan, False)):
        p, p_uav = _inside()
        (p if body == 0 else p_uav[body - 1])[axis] = value
        x = _state(p, p_uav, up, n)
        got = _reasons(x)
        assert got == _array_reasons(x, 0.15)
        name = ("bar", "uav1", "uav2")[body]
        assert any(r.startswith(f"geofence: {name} at (") for r in got) == fires, (value, got)


def test_cable_and_pitch_checks_match_the_array_form_on_random_states() -> None:
    rng = np.random.default_rng(4)
    fired = 0
    for _ in range(3000):
        p, p_uav = _inside()
        p[2] = rng.choice([0.05, 0.15, 1.0])  # resting, at the airborne height, flying
        cables = rng.normal(size=(2, 3)) + np.array([0.0, 0.0, 2.0])
        cables /= np.linalg.norm(cables, axis=1, keepdims=True)
        n = rng.normal(size=3) * np.array([1.0, 1.0, 0.4])
        n /= np.linalg.norm(n)
        if rng.uniform() < 0.05:
            cables[rng.integers(2), 2] = math.nan
        x = _state(p, p_uav, cables, n)
        got = _reasons(x)
        assert got == _array_reasons(x, 0.15)
        fired += bool(got)
    assert 300 < fired < 2700  # both outcomes, many times
