"""PoseFrame -> SystemState: positions, velocities, bar attitude and cables from mocap.

Filter: per body and per axis a critically damped alpha-beta (position-velocity) tracker,
stepped with the frames' capture-time differences dt (never their arrival times):

    x- = x + dt v,   r = z - x-,   x <- x- + alpha r,   v <- v + (beta / dt) r,
    alpha = 1 - rho^2,  beta = (1 - rho)^2,  rho = exp(-w dt),  w = 2 pi velocity_cutoff_hz.

Both error poles sit at rho = exp(-w dt) for every dt, so the discrete filter samples the
continuous observer with a double pole at -w, whatever the frame rate or jitter. Its transfer
functions are x^/z = (2 w s + w^2) / (s + w)^2 (no lag at low frequency: a constant-velocity
motion is tracked exactly) and v^/v = w^2 / (s + w)^2: the velocity is a second-order
low-pass with a low-frequency delay of 2 / w (31.8 ms at 10 Hz) and |H| = 1/2 at w. With
position noise sigma at sample time dt the velocity noise is, at steady state,
sigma / dt sqrt(2 beta^2 / (alpha (4 - 2 alpha - beta))).

The bar's unit vector n is its configured body axis rotated to the world frame; it is
tracked by the same filter (3 components), and omega = n x dn/dt (so n^T omega = 0).
Cable directions are n_i = (p_i - (p + d_i n)) / |.| of (3). With latency compensation the
positions and n of the bodies seen in the frame are predicted to the loop time t with the
filtered rates (age = t - capture_time). A body the frame lacks (or marks invalid) keeps its
last estimate; when it returns after a gap the filter's gains approach alpha = beta = 1, so
it restarts at the measurement with the gap's mean velocity. The state is invalid until every
body has been seen and while any is older than max_gap (capture time). Deterministic.

The arithmetic is one kernel (sitl/kernels.py), `estimate`, on one array that holds the state
and the estimate (layout below); `Estimator.step` calls it compiled and hands out views of the
array's rows as the `SystemState`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.signals import SystemState
from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import body_axis, quat_axis, yaw_of_quat
from sitl.kernels import compiled, freeze

__all__ = [
    "STATE_ROWS",
    "Estimator",
    "EstimatorParams",
    "alpha_beta_gains",
    "compiled_estimate",
    "estimate",
    "estimator_constants",
]


# The estimator's array, (STATE_ROWS, 3) float64. Rows 0-10, the estimate (SystemState):
# p, v, n, omega, p_uav (2 rows), v_uav (2), cable_dirs (2), (yaw_uav1, yaw_uav2, valid).
# Rows 11-22, the filter: per track (bar, uav1, uav2 positions, then the bar's n) its value,
# its rate, and (seen, time, yaw); seen 0.0 means never seen.
STATE_ROWS = 23
_TRACKS = 11  # the first track's row

_N_CONSTANTS = 7  # `estimator_constants`


@dataclass(frozen=True)
class EstimatorParams:
    """attachments: (d_1, d_2) m along n.  bar_axis: the bar body axis along n ("x", "y",
    "z", optionally with a "-" sign).  velocity_cutoff_hz: the filter's double-pole frequency
    (Hz).  latency_compensation: predict to the loop time.  max_gap: s, a body unseen longer
    than this makes the state invalid."""

    attachments: tuple[float, float]
    bar_axis: str = "x"
    velocity_cutoff_hz: float = 15.0
    latency_compensation: bool = True
    max_gap: float = 0.5


def alpha_beta_gains(dt: float, cutoff_hz: float) -> tuple[float, float]:
    """(alpha, beta) = (1 - rho^2, (1 - rho)^2) placing both error poles at
    rho = exp(-2 pi cutoff dt)."""
    rho = math.exp(-2.0 * math.pi * cutoff_hz * dt)
    return 1.0 - rho * rho, (1.0 - rho) * (1.0 - rho)


def estimator_constants(params: EstimatorParams) -> np.ndarray:
    """The kernel's constants, packed once, in the order it unpacks them: cutoff (Hz),
    latency compensation (1/0), max_gap (s), d_1, d_2 (m), the bar axis' index and sign."""
    axis, sign = body_axis(params.bar_axis)
    if params.velocity_cutoff_hz <= 0.0 or params.max_gap <= 0.0:
        raise ValueError("velocity_cutoff_hz and max_gap must be positive")
    d1, d2 = (float(d) for d in params.attachments)
    return np.array(
        [
            params.velocity_cutoff_hz,
            1.0 if params.latency_compensation else 0.0,
            params.max_gap,
            d1,
            d2,
            float(axis),
            sign,
        ]
    )


def _update(
    a: np.ndarray, k: int, z0: float, z1: float, z2: float, t: float, yaw: float, c: np.ndarray
) -> None:
    """The filter step of the module docstring on track k of `a`, in place."""
    r = _TRACKS + 3 * k
    if a[r + 2, 0] == 0.0:  # first sight
        a[r, 0], a[r, 1], a[r, 2] = z0, z1, z2
        a[r + 1, 0], a[r + 1, 1], a[r + 1, 2] = 0.0, 0.0, 0.0
        a[r + 2, 0], a[r + 2, 1], a[r + 2, 2] = 1.0, t, yaw
        return
    dt = t - a[r + 2, 1]
    if dt <= 0.0:  # a repeated or out-of-order frame: keep the estimate
        return
    alpha, beta = alpha_beta_gains(dt, c[0])  # c[0]: the cutoff
    kk = beta / dt
    x0, x1, x2 = a[r, 0], a[r, 1], a[r, 2]
    v0, v1, v2 = a[r + 1, 0], a[r + 1, 1], a[r + 1, 2]
    q0, q1, q2 = x0 + dt * v0, x1 + dt * v1, x2 + dt * v2  # prediction
    r0, r1, r2 = z0 - q0, z1 - q1, z2 - q2
    a[r, 0], a[r, 1], a[r, 2] = q0 + alpha * r0, q1 + alpha * r1, q2 + alpha * r2
    a[r + 1, 0], a[r + 1, 1], a[r + 1, 2] = v0 + kk * r0, v1 + kk * r1, v2 + kk * r2
    a[r + 2, 1], a[r + 2, 2] = t, yaw


def _fold(
    a: np.ndarray, k: int, pos: np.ndarray, quat: np.ndarray, tc: float, c: np.ndarray
) -> None:
    """Body k's pose (position (3,), quaternion (4,) x, y, z, w) into its track, and for the
    bar its n into the attitude track; a pose with a non-finite value or a zero quaternion is
    skipped."""
    z0, z1, z2 = pos[0], pos[1], pos[2]
    qx, qy, qz, qw = quat[0], quat[1], quat[2], quat[3]
    for v in (z0, z1, z2, qx, qy, qz, qw):
        if not math.isfinite(v):
            return
    qq = qx * qx + qy * qy + qz * qz + qw * qw
    if qq == 0.0:
        return
    nq = math.sqrt(qq)
    q = (qx / nq, qy / nq, qz / nq, qw / nq)
    yaw = yaw_of_quat(q)
    _update(a, k, z0, z1, z2, tc, yaw, c)
    if k == 0:
        _, _, _, _, _, axis, sign = c[:_N_CONSTANTS]
        n0, n1, n2 = quat_axis(q, int(axis), sign)
        _update(a, 3, n0, n1, n2, tc, yaw, c)


_PREDICTED_ROWS = (0, 4, 5, 2)  # where _output puts each track's predicted value


def _output(a: np.ndarray, tc: float, t: float, c: np.ndarray) -> None:
    """Rows 0-10 of `a`: the estimate at loop time t from the tracks (NaN and invalid until
    every track has been seen)."""
    _, latency, max_gap, arm1, arm2, _, _ = c[:_N_CONSTANTS]  # arm_i: d_i
    for k in range(4):
        if a[_TRACKS + 3 * k + 2, 0] == 0.0:
            for i in range(_TRACKS):
                a[i, 0], a[i, 1], a[i, 2] = math.nan, math.nan, math.nan
            a[10, 2] = 0.0
            return
    age = 0.0
    if latency != 0.0:
        age = t - tc
        if age < 0.0:  # max(t - tc, 0.0)
            age = 0.0
    # each track's value moved on by `age`, if it is as of this frame (a held, lost body is
    # not extrapolated), into rows p, p_uav and (before normalising) n
    for k in range(4):
        row, r = _PREDICTED_ROWS[k], _TRACKS + 3 * k
        held = a[r + 2, 1] != tc
        for i in range(3):
            a[row, i] = a[r, i] if held else a[r, i] + age * a[r + 1, i]
    p0, p1, p2 = a[0, 0], a[0, 1], a[0, 2]
    a0, a1, a2 = a[2, 0], a[2, 1], a[2, 2]
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    n0, n1, n2 = a0 / na, a1 / na, a2 / na
    ra = _TRACKS + 10  # the attitude track's rate row
    r0, r1, r2 = a[ra, 0], a[ra, 1], a[ra, 2]
    cc = n0 * r0 + n1 * r1 + n2 * r2
    d0, d1, d2 = r0 - n0 * cc, r1 - n1 * cc, r2 - n2 * cc  # tangent part of dn/dt
    a[1, 0], a[1, 1], a[1, 2] = a[_TRACKS + 1, 0], a[_TRACKS + 1, 1], a[_TRACKS + 1, 2]
    a[2, 0], a[2, 1], a[2, 2] = n0, n1, n2
    a[3, 0], a[3, 1], a[3, 2] = n1 * d2 - n2 * d1, n2 * d0 - n0 * d2, n0 * d1 - n1 * d0
    for i in range(2):
        u0, u1, u2 = a[4 + i, 0], a[4 + i, 1], a[4 + i, 2]
        d = arm1 if i == 0 else arm2
        e0, e1, e2 = u0 - (p0 + d * n0), u1 - (p1 + d * n1), u2 - (p2 + d * n2)
        ne = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        rv = _TRACKS + 3 * (1 + i) + 1
        a[6 + i, 0], a[6 + i, 1], a[6 + i, 2] = a[rv, 0], a[rv, 1], a[rv, 2]
        a[8 + i, 0], a[8 + i, 1], a[8 + i, 2] = e0 / ne, e1 / ne, e2 / ne
    valid = True
    for k in range(3):
        if not (tc - a[_TRACKS + 3 * k + 2, 1] <= max_gap):
            valid = False
    a[10, 0], a[10, 1] = a[_TRACKS + 5, 2], a[_TRACKS + 8, 2]
    a[10, 2] = 1.0 if valid else 0.0


def estimate(
    state: np.ndarray,
    c: np.ndarray,
    p0: np.ndarray,
    q0: np.ndarray,
    p1: np.ndarray,
    q1: np.ndarray,
    p2: np.ndarray,
    q2: np.ndarray,
    seen: int,
    tc: float,
    t: float,
) -> np.ndarray:
    """One frame into a copy of `state` (the array of the module's layout): the poses of
    the bar, uav1 and uav2 (position (3,), quaternion (4,)), `seen` a bit per body the frame
    carries valid (1 bar, 2 uav1, 4 uav2), captured at tc, estimated at loop time t (s);
    `c` from `estimator_constants`. Returns the new array."""
    a = state.copy()
    for k in range(3):  # one call site of _fold: a third of the compile time of three
        if seen & (1 << k):
            if k == 0:
                pos, quat = p0, q0
            elif k == 1:
                pos, quat = p1, q1
            else:
                pos, quat = p2, q2
            _fold(a, k, pos, quat, tc, c)
    _output(a, tc, t, c)
    return a


@functools.cache
def compiled_estimate() -> Callable[..., np.ndarray]:
    """`estimate` compiled and frozen on the loop's argument types (`sitl.kernels.freeze`):
    compiled or loaded when the first `Estimator` is built (or the flight's kernels are
    warmed), never at a tick."""
    kernel = compiled(
        estimate,
        _fold=compiled(
            _fold,
            yaw_of_quat=compiled(yaw_of_quat),
            quat_axis=compiled(quat_axis),
            _update=compiled(_update, alpha_beta_gains=compiled(alpha_beta_gains)),
        ),
        _output=compiled(_output),
    )
    p, q = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    state = np.zeros((STATE_ROWS, 3))
    return freeze(kernel, state, np.ones(_N_CONSTANTS), p, q, p, q, p, q, 7, 0.0, 0.0, outputs=0)


_MISSING = BodyPose("", np.full(3, np.nan), np.full(4, np.nan), False)


class Estimator:
    """Turns mocap frames into `SystemState`s; `step` is pure (its state is the array of the
    module's layout, a new one each step)."""

    def __init__(
        self, params: EstimatorParams, body_names: Sequence[str] = ("bar", "uav1", "uav2")
    ):
        if len(body_names) != 3:
            raise ValueError("body_names must be (bar, uav1, uav2)")
        self.params = params
        self.body_names = tuple(body_names)
        self._constants = estimator_constants(params)
        self._estimate = compiled_estimate()

    def initial_state(self) -> np.ndarray:
        """Nothing seen yet."""
        return np.zeros((STATE_ROWS, 3))

    def _poses(self, frame: PoseFrame) -> tuple[BodyPose, BodyPose, BodyPose]:
        """The frame's poses in body_names order (`_MISSING` for one it lacks)."""
        bodies = frame.bodies
        out = []
        for k, name in enumerate(self.body_names):
            if k < len(bodies) and bodies[k].name == name:
                out.append(bodies[k])
            else:
                try:
                    out.append(frame.body(name))
                except KeyError:
                    out.append(_MISSING)
        b0, b1, b2 = out
        return b0, b1, b2

    def step(self, state: np.ndarray, frame: PoseFrame, t: float) -> tuple[np.ndarray, SystemState]:
        """Fold one frame in and return the estimate at loop time t (s)."""
        bodies = frame.bodies
        n0, n1, n2 = self.body_names
        if (
            len(bodies) >= 3
            and bodies[0].name == n0
            and bodies[1].name == n1
            and bodies[2].name == n2
        ):
            b0, b1, b2 = bodies[0], bodies[1], bodies[2]  # the usual case: our order
        else:
            b0, b1, b2 = self._poses(frame)
        seen = (1 if b0.valid else 0) | (2 if b1.valid else 0) | (4 if b2.valid else 0)
        tc = frame.capture_time
        a = self._estimate(  # poses of another kind: `sitl.kernels.FrozenKernel`'s rule
            state,
            self._constants,
            b0.position,
            b0.orientation,
            b1.position,
            b1.orientation,
            b2.position,
            b2.orientation,
            seen,
            tc,
            t,
        )
        return a, _system_state(a, tc, t)


def _system_state(a: np.ndarray, tc: float, t: float) -> SystemState:
    """The estimate in the estimator's array `a` as a SystemState of views of its rows."""
    return SystemState(
        t, tc, a[0], a[1], a[2], a[3], a[4:6], a[6:8], a[10, 0:2], a[8:10], a.item(10, 2) != 0.0
    )
