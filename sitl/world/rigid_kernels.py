"""The rigid world's kernels (sitl/world/rigid_world.py): one RK4 step of the plant with the
vehicles' attitude loops (36), the STABILIZE handling of an RC override, the thrust with
battery drain, and the true poses; plain Python on the world's one float array, compiled in
`world_kernels` (the Kernels convention, docs/architecture.md).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

from mocap.geometry import quat_from_axes_xz, quat_from_z_heading, quat_of_axis, shepperd
from sitl.kernels import compiled, uncompiled_if
from sitl.model.arducopter import (
    compiled_stabilize,
    compiled_thrust,
    stabilize_floats,
    thrust_direction_floats,
    thrust_floats,
)
from sitl.model.rigid import compiled_step, step_flat

__all__ = ["Kernels", "target_direction", "turn", "vehicle_thrust", "world_kernels", "write_poses"]

# The world's state, one float array (kernels read and write it in place): the plant's 24
# floats (`sitl.model.rigid.to_flat` order) and the thrust directions r_1, r_2, then per vehicle
# its heading (rad, ENU), motor throttle, heading rate (rad/s, ENU), roll/pitch targets (rad,
# ArduPilot NED) and target direction r_d.
HEAD, THR, YAW, TILT, RD, SIZE = 30, 32, 34, 36, 40, 46
# The advance kernel's constants: `plant_constants` (9), k_θ, the largest step, t0, then per
# vehicle `arducopter.thrust_constants` (5 each).
GAIN, STEP, T0, THRUST = 9, 10, 11, 12


def target_direction(s: np.ndarray, i: int) -> None:
    """r_d of vehicle i (`arducopter.thrust_direction_floats` of its tilt targets and
    heading) into s."""
    k = RD + 3 * i
    s[k], s[k + 1], s[k + 2] = thrust_direction_floats(
        s[TILT + 2 * i], s[TILT + 2 * i + 1], s[HEAD + i]
    )


def _set_rc(s: np.ndarray, vc: np.ndarray, i: int, r: int, p: int, t: int, y: int) -> None:
    """`World.set_rc`'s arithmetic: STABILIZE's targets of the raw roll, pitch, throttle and
    yaw fields (`arducopter.stabilize_floats` with vehicle i's constants vc[i]) into s; r_d
    recomputed when the tilt targets changed (compiled in `_kernels`)."""
    roll, pitch, throttle, yaw_rate = stabilize_floats(r, p, t, y, vc[i])
    s[THR + i] = throttle
    s[YAW + i] = -yaw_rate  # StabilizeTargets.yaw_rate is NED (clockwise from above)
    k = TILT + 2 * i
    if roll != s[k] or pitch != s[k + 1]:
        s[k] = roll
        s[k + 1] = pitch
        target_direction(s, i)


def _set_rc_pair(
    s: np.ndarray,
    vc: np.ndarray,
    r0: int,
    p0: int,
    t0: int,
    y0: int,
    r1: int,
    p1: int,
    t1: int,
    y1: int,
) -> None:
    """`_set_rc` of vehicle 0, then of vehicle 1."""
    _set_rc(s, vc, 0, r0, p0, t0, y0)
    _set_rc(s, vc, 1, r1, p1, t1, y1)


def vehicle_thrust(s: np.ndarray, kc: np.ndarray, i: int, t: float) -> float:
    """Vehicle i's delivered thrust (N) at time t (`arducopter.delivered_thrust`)."""
    k = THRUST + 5 * i
    ft = t - kc[T0]
    return thrust_floats(s[THR + i], ft, kc[k], kc[k + 1], kc[k + 2], kc[k + 3], kc[k + 4])


def _step(s: np.ndarray, kc: np.ndarray, t: float, t_next: float) -> float:
    """One step from t to t_next: the attitude loop (36) in closed form (`turn`), the plant
    by RK4 with u_i = T_i r_i at the stage times, thrust linear over the step (battery);
    then each heading at its RC rate (r_d follows). Returns t_next."""
    h = t_next - t
    c = (kc[0], kc[1], kc[2], kc[3], kc[4], kc[5], kc[6], kc[7], kc[8])
    rd0 = (s[RD], s[RD + 1], s[RD + 2])
    rd1 = (s[RD + 3], s[RD + 4], s[RD + 5])
    Ta0, Ta1 = vehicle_thrust(s, kc, 0, t), vehicle_thrust(s, kc, 1, t)
    Tb0, Tb1 = vehicle_thrust(s, kc, 0, t_next), vehicle_thrust(s, kc, 1, t_next)
    x = _world_step(s[:30], rd0, rd1, Ta0, Ta1, Tb0, Tb1, kc[GAIN], h, c)
    for j in range(30):
        s[j] = x[j]
    for i in range(2):
        if s[YAW + i] != 0.0:
            s[HEAD + i] += s[YAW + i] * h
            target_direction(s, i)
    return t_next


def _advance(s: np.ndarray, kc: np.ndarray, t: float, t_end: float) -> float:
    """`World.advance` between impulses: from t to t_end in steps <= the largest step, the
    last one shortened to land on t_end; returns the new time (t when already there, up to
    rounding of the callers' event times)."""
    step = kc[STEP]
    span = t_end - t
    if span <= 1e-12:
        return t_end if t_end > t else t
    n = max(1, math.ceil(span / step - 1e-9))
    t_start = t
    for k in range(1, n):
        t = _step(s, kc, t, t_start + k * step)
    return _step(s, kc, t, t_end)


def _truth_poses(s: np.ndarray, out: np.ndarray) -> None:
    """`World.truth_array` into out (3, 7): the bar's pose of n (`quat_of_axis`), each
    vehicle's of its thrust direction and heading (`quat_from_z_heading`)."""
    q = quat_of_axis((s[6], s[7], s[8]))
    q1 = quat_from_z_heading((s[24], s[25], s[26]), s[HEAD])
    q2 = quat_from_z_heading((s[27], s[28], s[29]), s[HEAD + 1])
    write_poses(out, s, 0, 12, 15, q, q1, q2)


def write_poses(
    out: np.ndarray,
    x: np.ndarray,
    i0: int,
    i1: int,
    i2: int,
    q: Sequence[float],
    q1: Sequence[float],
    q2: Sequence[float],
) -> None:
    """out (3, 7), rows bar, uav1, uav2: the positions x[i0:i0 + 3], x[i1:...], x[i2:...]
    and the quaternions q, q1, q2 (what the worlds' truth kernels share)."""
    for j in range(3):
        out[0, j] = x[i0 + j]
        out[1, j] = x[i1 + j]
        out[2, j] = x[i2 + j]
    for j in range(4):
        out[0, 3 + j] = q[j]
        out[1, 3 + j] = q1[j]
        out[2, 3 + j] = q2[j]


Kernels = tuple[Callable[..., float], Callable[..., None], Callable[..., None], Callable[..., None]]


def world_kernels(plain: bool = False) -> Kernels:
    """The world's kernels: advance (state, constants, t, t_end) -> t, set_rc (state,
    stabilize constants, i, raw roll, pitch, throttle, yaw), set_rc_pair (both vehicles' raw
    fields) and truth (state, out (3, 7)): compiled (built on first use), or their uncompiled
    selves (`sitl.kernels.uncompiled`)."""
    return uncompiled_if(_compiled_kernels(), plain)


@functools.cache
def _compiled_kernels() -> Kernels:
    direction = compiled(
        target_direction, thrust_direction_floats=compiled(thrust_direction_floats)
    )
    world_step = compiled(_world_step, turn=compiled(turn), step_flat=compiled_step())
    thrust = compiled(vehicle_thrust, thrust_floats=compiled_thrust())
    step = compiled(
        _step, vehicle_thrust=thrust, _world_step=world_step, target_direction=direction
    )
    axes = compiled(quat_from_axes_xz, shepperd=compiled(shepperd))
    truth = compiled(
        _truth_poses,
        quat_of_axis=compiled(quat_of_axis, quat_from_axes_xz=axes),
        quat_from_z_heading=compiled(quat_from_z_heading, quat_from_axes_xz=axes),
        write_poses=compiled(write_poses),
    )
    set_rc = compiled(_set_rc, stabilize_floats=compiled_stabilize(), target_direction=direction)
    pair = compiled(_set_rc_pair, _set_rc=set_rc)
    return compiled(_advance, _step=step), set_rc, pair, truth


def _world_step(
    x: np.ndarray,
    rd0: Sequence[float],
    rd1: Sequence[float],
    Ta0: float,
    Ta1: float,
    Tb0: float,
    Tb1: float,
    k: float,
    h: float,
    c: Sequence[float],
) -> np.ndarray:
    """`World._step`'s arithmetic on the flat state x (30,): (36) in closed form for each
    thrust direction (`turn`, at the step's middle and end), u_i = T_i r_i at the three RK4
    stage times with thrust Ta at the start, Tb at the end (linear between), one RK4 step of
    (6) and the projection onto (1). Returns the new (30,) state (compiled below)."""
    r00 = (x[24], x[25], x[26])
    r01 = (x[27], x[28], x[29])
    rm0 = turn(r00, rd0, k * 0.5 * h)
    rm1 = turn(r01, rd1, k * 0.5 * h)
    r10 = turn(r00, rd0, k * h)
    r11 = turn(r01, rd1, k * h)
    T1m = 0.5 * (Ta0 + Tb0)
    T2m = 0.5 * (Ta1 + Tb1)
    y = step_flat(
        x[:24],
        (Ta0 * r00[0], Ta0 * r00[1], Ta0 * r00[2], Ta1 * r01[0], Ta1 * r01[1], Ta1 * r01[2]),
        (T1m * rm0[0], T1m * rm0[1], T1m * rm0[2], T2m * rm1[0], T2m * rm1[1], T2m * rm1[2]),
        (Tb0 * r10[0], Tb0 * r10[1], Tb0 * r10[2], Tb1 * r11[0], Tb1 * r11[1], Tb1 * r11[2]),
        h,
        c,
    )
    out = np.empty(30)
    out[:24] = y
    out[24], out[25], out[26] = r10
    out[27], out[28], out[29] = r11
    return out


def turn(r: Sequence[float], rd: Sequence[float], kt: float) -> tuple[float, float, float]:
    """The solution of (36), r' = k (r_d − (r_dᵀ r) r), after time t with kt = k t, r_d fixed.

    r stays in the plane of r(0) and r_d, its angle θ to r_d obeying θ' = −k sin θ, so
    tan(θ/2) = tan(θ0/2) e^{−kt}. With c0 = r_dᵀ r(0), w = r(0) − c0 r_d and
    s² = e^{−2kt} (1 − c0)/(1 + c0): r = (r_d (1 − s²) + 2 e^{−kt} w / (1 + c0)) / (1 + s²).
    (Undefined only for r(0) = −r_d, as (36) itself.)
    """
    r0, r1, r2 = r
    d0, d1, d2 = rd
    c0 = d0 * r0 + d1 * r1 + d2 * r2
    if c0 >= 1.0:
        return (d0, d1, d2)
    e = math.exp(-kt)
    ip = 1.0 / (1.0 + c0)
    s2 = e * e * (1.0 - c0) * ip
    a = 1.0 - s2
    b = 2.0 * e * ip
    q = 1.0 / (1.0 + s2)
    x0 = (a * d0 + b * (r0 - c0 * d0)) * q
    x1 = (a * d1 + b * (r1 - c0 * d1)) * q
    x2 = (a * d2 + b * (r2 - c0 * d2)) * q
    n = 1.0 / math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return (x0 * n, x1 * n, x2 * n)
