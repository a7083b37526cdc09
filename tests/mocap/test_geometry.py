"""mocap.geometry: rotations, body axes, ZYX Euler angles and cable angles (the one module
every package takes them from)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.geometry import (
    axis_zyx,
    body_axis,
    cable_angle,
    quat_axis,
    quat_to_matrix,
    rotation_zyx,
    zyx_pitch_yaw,
)


def _quats(n: int, seed: int = 3) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quaternion_matrices_one_or_many() -> None:
    """An (N, 4) array gives the N matrices of the quaternions one by one, bit for bit (the
    same arithmetic), each a rotation (orthonormal, det 1 to 1e-12)."""
    q = _quats(300)
    many = quat_to_matrix(q)
    assert many.shape == (300, 3, 3)
    assert np.array_equal(many, np.array([quat_to_matrix(v) for v in q]))
    assert quat_to_matrix(q[:4].reshape(2, 2, 4)).shape == (2, 2, 3, 3)
    np.testing.assert_allclose(
        many @ many.transpose(0, 2, 1), np.broadcast_to(np.eye(3), many.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(many), 1.0, atol=1e-12)


def test_body_axis_names_and_the_world_direction_of_that_axis() -> None:
    assert body_axis("x") == (0, 1.0)
    assert body_axis("-y") == (1, -1.0)
    assert body_axis(" +Z ") == (2, 1.0)
    with pytest.raises(ValueError, match="bar_axis 'w' is not one of"):
        body_axis("w")
    for q in _quats(50):
        m = quat_to_matrix(q)
        for name in ("x", "y", "z", "-x", "-y", "-z"):
            k, sign = body_axis(name)
            # the column of the matrix, as the flight and identify read the bar's n
            assert np.array_equal(np.array(quat_axis(q, k, sign)), sign * m[:, k])


def test_zyx_euler_angles() -> None:
    """R = Rz(yaw) Ry(pitch) Rx(roll) is a rotation whose x-axis is `axis_zyx` (roll does
    not move it), and `zyx_pitch_yaw` inverts `axis_zyx` for |pitch| < pi/2 (to 1e-12 rad:
    asin and atan2 of rounded components)."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        roll, yaw = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-1.5, 1.5)
        r = rotation_zyx(roll, pitch, yaw)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(r[:, 0], axis_zyx(pitch, yaw), atol=1e-15)
        p, y = zyx_pitch_yaw(np.array(axis_zyx(pitch, yaw)))
        assert float(p) == pytest.approx(pitch, abs=1e-12)
        assert float(y) == pytest.approx(yaw, abs=1e-12)
    expected = [
        math.cos(math.pi / 7) * math.cos(math.pi / 8),
        math.sin(math.pi / 7) * math.cos(math.pi / 8),
        -math.sin(math.pi / 8),
    ]
    np.testing.assert_allclose(
        rotation_zyx(0.0, math.pi / 8, math.pi / 7)[:, 0], expected, atol=1e-15
    )
    # many axes at once: one pitch and yaw each
    axes = np.array([axis_zyx(0.1 * k, 0.3 * k) for k in range(10)])
    pitches, yaws = zyx_pitch_yaw(axes)
    np.testing.assert_allclose(pitches, 0.1 * np.arange(10), atol=1e-12)
    np.testing.assert_allclose(np.cos(yaws - 0.3 * np.arange(10)), 1.0, atol=1e-12)


def test_cable_angle_from_vertical() -> None:
    assert cable_angle(1.0) == 0.0
    assert cable_angle(0.0) == pytest.approx(math.pi / 2, abs=1e-15)
    assert cable_angle(-1.0) == pytest.approx(math.pi, abs=1e-15)
    assert cable_angle(math.cos(0.3)) == pytest.approx(0.3, abs=1e-12)
    # a component rounded past 1 is vertical, not a math domain error; unknown stays unknown
    assert cable_angle(1.0 + 1e-15) == 0.0
    assert cable_angle(-1.0 - 1e-15) == pytest.approx(math.pi, abs=1e-15)
    assert math.isnan(cable_angle(math.nan))


def test_compiled_cable_angle_and_zyx_axis_equal_plain() -> None:
    """Compiled as a kernel compiles them (numba, no fast-math), bit for bit."""
    from sitl.kernels import compiled

    angle, axis = compiled(cable_angle), compiled(axis_zyx)
    rng = np.random.default_rng(2)
    for cz in (*rng.uniform(-1.0, 1.0, 300), 1.0 + 1e-15, -1.0 - 1e-15, 1.0, -1.0):
        assert angle(float(cz)) == cable_angle(float(cz))
    assert math.isnan(angle(math.nan))
    for pitch, yaw in rng.uniform(-3.0, 3.0, (300, 2)):
        assert axis(float(pitch), float(yaw)) == axis_zyx(float(pitch), float(yaw))
