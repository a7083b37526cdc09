"""The geometry every package shares: rotations, body axes, Euler angles, cable angles.

Quaternions are (x, y, z, w), scalar last, as Foxglove uses; rotation matrices map body
coordinates to world coordinates (world frame z up, the papers' e3). Euler angles are ZYX,
R = Rz(yaw) Ry(pitch) Rx(roll) (T Table I, errata), except `ned_euler`'s, which are
ArduPilot's (NED world, FRD body). The helpers on plain floats (those that build no numpy
array) also compile with numba: a kernel elsewhere passes them to `sitl.kernels.compiled` as
deps (mocap itself imports neither sitl nor numba).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "axis_zyx",
    "body_axis",
    "cable_angle",
    "heading",
    "matrix_to_quat",
    "ned_euler",
    "quat_axis",
    "quat_from_axes_xz",
    "quat_from_axis_yaw",
    "quat_from_rotvec",
    "quat_from_yaw",
    "quat_from_z_heading",
    "quat_multiply",
    "quat_of_axis",
    "quat_to_matrix",
    "rotate_z",
    "rotation_zyx",
    "skew",
    "yaw_of_quat",
    "zyx_pitch_yaw",
]


def skew(a: np.ndarray) -> np.ndarray:
    """S(a) of the papers' notation: S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def quat_to_matrix(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Rotation matrix (3, 3) (body to world) of a unit quaternion (x, y, z, w); of an
    (..., 4) array of them, the (..., 3, 3) matrices."""
    a = np.asarray(q, dtype=float)
    one = a.ndim == 1
    x, y, z, w = map(float, a) if one else np.moveaxis(a, -1, 0)
    m = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return m if one else np.moveaxis(m, (0, 1), (-2, -1))


def body_axis(name: str) -> tuple[int, float]:
    """The body axis a name such as ``"x"`` or ``"-y"`` means (the config's
    `mocap.bar_axis`): its index (0 x, 1 y, 2 z) and sign, for `quat_axis`."""
    axis = name.strip().lower()
    key = axis.lstrip("+-")
    if key not in ("x", "y", "z"):
        raise ValueError(f"bar_axis {name!r} is not one of x, y, z, -x, -y, -z")
    return "xyz".index(key), -1.0 if axis.startswith("-") else 1.0


def quat_axis(
    q: Sequence[float] | np.ndarray, axis: int, sign: float = 1.0
) -> tuple[float, float, float]:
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
        raise ValueError("axis must be 0 (x), 1 (y) or 2 (z)")  # constant: cheap in numba
    if sign == 1.0:
        return col
    return (sign * col[0], sign * col[1], sign * col[2])


def shepperd(
    m00: float,
    m01: float,
    m02: float,
    m10: float,
    m11: float,
    m12: float,
    m20: float,
    m21: float,
    m22: float,
) -> tuple[float, float, float, float]:
    """Shepperd's method: the quaternion (x, y, z, w), not yet normalised, of the rotation
    matrix with entries m[r][c] (the one copy `matrix_to_quat`, `quat_from_axes_xz` and the
    Qualisys source share; each normalises as its callers need)."""
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (`shepperd`)."""
    out = np.array(shepperd(*np.asarray(r, dtype=float).ravel().tolist()))
    out /= np.linalg.norm(out)
    return -out if out[3] < 0.0 else out


def quat_from_axis_yaw(axis: np.ndarray) -> np.ndarray:
    """`quat_of_axis` of the direction of `axis` (any length), as an array."""
    x = np.asarray(axis, dtype=float)
    return np.array(quat_of_axis(tuple(float(v) for v in x / np.linalg.norm(x))))


def yaw_of_quat(q: np.ndarray | Sequence[float]) -> float:
    """Heading (rad, about world z, from world x toward world y) of a body's x-axis."""
    x, y, z, w = map(float, q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def heading(v: Sequence[float] | np.ndarray) -> float:
    """Heading (rad, about world z, from world x toward world y) of a direction v."""
    return math.atan2(float(v[1]), float(v[0]))


def rotate_z(v: Sequence[float] | np.ndarray, angle: float) -> tuple[float, float, float]:
    """The horizontal part of v rotated by `angle` rad about world z (z set to 0)."""
    c, s = math.cos(angle), math.sin(angle)
    x, y = float(v[0]), float(v[1])
    return (c * x - s * y, s * x + c * y, 0.0)


def quat_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by `yaw` rad about world z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quat_from_axes_xz(x: Sequence[float], z: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w), w >= 0, of the frame with unit axes x ⊥ z (y = z × x);
    plain floats (`shepperd`, as `matrix_to_quat`)."""
    x0, x1, x2 = x
    z0, z1, z2 = z
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    q = shepperd(x0, y0, z0, x1, y1, z1, x2, y2, z2)  # columns x, y, z
    k = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0.0:
        k = -k
    return (q[0] * k, q[1] * k, q[2] * k, q[3] * k)


def quat_of_axis(n: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion whose body x-axis is the unit vector n and whose body y-axis is horizontal
    (no roll about n), in plain floats: the pose of a bar whose attitude is only n."""
    nx, ny, nz = n
    yx, yy = -ny, nx  # e3 × n
    r = math.hypot(yx, yy)
    if r < 1e-9:
        yx, yy = 0.0, 1.0
    else:
        yx, yy = yx / r, yy / r
    # z = x × y with y = (yx, yy, 0)
    z = (-nz * yy, nz * yx, nx * yy - ny * yx)
    return quat_from_axes_xz((nx, ny, nz), z)


def quat_from_z_heading(r: Sequence[float], psi: float) -> tuple[float, float, float, float]:
    """Attitude (body FLU to world) with body z along the thrust direction r and body x in
    the vertical plane of the heading (ZYX Euler yaw = psi, rad)."""
    rx, ry, rz = r
    hx, hy = math.cos(psi), math.sin(psi)
    k = hx * rx + hy * ry
    xx, xy, xz = hx - k * rx, hy - k * ry, -k * rz
    s = 1.0 / math.sqrt(xx * xx + xy * xy + xz * xz)
    return quat_from_axes_xz((xx * s, xy * s, xz * s), (rx, ry, rz))


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Hamilton product a b of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_from_rotvec(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of the rotation vector (x, y, z) rad."""
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-12:
        return (0.5 * x, 0.5 * y, 0.5 * z, 1.0)
    s = math.sin(0.5 * a) / a
    return (x * s, y * s, z * s, math.cos(0.5 * a))


def rotation_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (rad), the Euler angles of T Table I (errata: ZYX)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def axis_zyx(pitch: float, yaw: float) -> tuple[float, float, float]:
    """R e1 of `rotation_zyx(roll, pitch, yaw)` (roll does not enter), plain floats: the
    body x-axis (a load's axis n) of ZYX Euler angles (rad)."""
    c = math.cos(pitch)
    return (math.cos(yaw) * c, math.sin(yaw) * c, -math.sin(pitch))


def zyx_pitch_yaw(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ZYX pitch and yaw (rad) of the rotations whose unit body x-axes (R e1) are `axis`
    (..., 3); the inverse of `axis_zyx` (both angles depend on R e1 alone)."""
    a = np.asarray(axis, dtype=float)
    return -np.arcsin(np.clip(a[..., 2], -1.0, 1.0)), np.arctan2(a[..., 1], a[..., 0])


def cable_angle(cz: float) -> float:
    """Angle from vertical (rad) of a unit cable direction whose world z component is cz:
    acos of cz clamped to [-1, 1], NaN (an unknown direction) kept. Plain floats."""
    cz = -1.0 if cz < -1.0 else cz
    return math.acos(1.0 if cz > 1.0 else cz)


def ned_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """ArduPilot roll, pitch, yaw (rad, NED world / FRD body) of a body (FLU) to world (ENU:
    x east, y north, z up) quaternion (x, y, z, w).

    R_ned = A R B with A the ENU -> NED swap (x, y, z) -> (y, x, -z) and B = diag(1, -1, -1)
    (FRD -> FLU); then the ZYX Euler angles of R_ned. Heading h (about +z from +x) gives
    yaw = pi/2 - h (wrapped to (-pi, pi]); roll is unchanged and pitch changes sign.
    """
    x, y, z, w = map(float, q)
    # the entries of R (body FLU -> world ENU) that R_ned = A R B needs: rows (r1, r0, -r2),
    # columns 1 and 2 negated
    n00 = 2 * (x * y + z * w)  # r10
    n10 = 1 - 2 * (y * y + z * z)  # r00
    n20 = -2 * (x * z - y * w)  # -r20
    n21 = 2 * (y * z + x * w)  # r21
    n22 = 1 - 2 * (x * x + y * y)  # r22
    roll = math.atan2(n21, n22)
    pitch = -math.asin(max(-1.0, min(1.0, n20)))
    yaw = math.atan2(n10, n00)
    return roll, pitch, yaw
