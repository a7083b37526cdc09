"""Rotation helpers shared by every package.

Quaternions are (x, y, z, w), scalar last, as Foxglove uses; rotation matrices map body
coordinates to world coordinates (world frame z up, the papers' e3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "matrix_to_quat",
    "quat_axis",
    "quat_from_axis_yaw",
    "quat_to_matrix",
    "skew",
    "yaw_of_quat",
]


def skew(a: np.ndarray) -> np.ndarray:
    """S(a) of the papers' notation: S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body to world) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = map(float, q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_axis(q: Sequence[float], axis: int, sign: float = 1.0) -> tuple[float, float, float]:
    """Column `axis` (0 = x, 1 = y, 2 = z) of `quat_to_matrix(q)` times `sign`, in plain
    floats: the world direction of a body axis (unit quaternion (x, y, z, w))."""
    x, y, z, w = q
    if axis == 0:
        col = (1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w))
    elif axis == 1:
        col = (2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w))
    elif axis == 2:
        col = (2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y))
    else:
        raise ValueError(f"axis must be 0, 1 or 2, got {axis}")
    if sign == 1.0:
        return col
    return (sign * col[0], sign * col[1], sign * col[2])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0.0 else out


def quat_from_axis_yaw(axis: np.ndarray) -> np.ndarray:
    """Quaternion whose body x-axis is the unit vector `axis` and whose body y-axis is
    horizontal (no roll about the axis): the pose of a bar whose attitude is only n."""
    x = np.asarray(axis, dtype=float)
    x = x / np.linalg.norm(x)
    y = np.cross(np.array([0.0, 0.0, 1.0]), x)
    ny = np.linalg.norm(y)
    y = np.array([0.0, 1.0, 0.0]) if ny < 1e-9 else y / ny
    z = np.cross(x, y)
    return matrix_to_quat(np.column_stack((x, y, z)))


def yaw_of_quat(q: np.ndarray | Sequence[float]) -> float:
    """Heading (rad, about world z, from world x toward world y) of a body's x-axis."""
    x, y, z, w = map(float, q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
