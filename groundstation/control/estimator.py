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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from groundstation.signals import SystemState
from mocap.frames import PoseFrame
from mocap.geometry import quat_axis, yaw_of_quat

__all__ = ["Estimator", "EstimatorParams", "EstimatorState", "Track", "alpha_beta_gains"]

_AXES = {"x": 0, "y": 1, "z": 2}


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


@dataclass(frozen=True)
class Track:
    """One body's filter. value: position (m) or, for the bar's attitude, n, as 3 plain
    floats.  rate: its derivative (3 floats).  time: s, capture time of the last accepted
    sample.  yaw: rad, heading from the last quaternion."""

    value: tuple[float, float, float]
    rate: tuple[float, float, float]
    time: float
    yaw: float


@dataclass(frozen=True)
class EstimatorState:
    """positions: one Track (or None, never seen) per body, in body_names order.
    attitude: the bar's n Track (or None)."""

    positions: tuple[Track | None, ...]
    attitude: Track | None


def alpha_beta_gains(dt: float, cutoff_hz: float) -> tuple[float, float]:
    """(alpha, beta) placing both error poles at exp(-2 pi cutoff dt)."""
    rho = math.exp(-2.0 * math.pi * cutoff_hz * dt)
    return 1.0 - rho * rho, (1.0 - rho) ** 2


def _update(track: Track | None, z: Sequence[float], t: float, yaw: float, cutoff: float) -> Track:
    """The filter step of the module docstring, in plain floats."""
    if track is None:
        return Track(
            value=cast("tuple[float, float, float]", tuple(z)),
            rate=(0.0, 0.0, 0.0),
            time=t,
            yaw=yaw,
        )
    dt = t - track.time
    if dt <= 0.0:  # a repeated or out-of-order frame: keep the estimate
        return track
    alpha, beta = alpha_beta_gains(dt, cutoff)
    k = beta / dt
    (x0, x1, x2), (v0, v1, v2) = track.value, track.rate
    q0, q1, q2 = x0 + dt * v0, x1 + dt * v1, x2 + dt * v2  # prediction
    r0, r1, r2 = z[0] - q0, z[1] - q1, z[2] - q2
    return Track(
        value=(q0 + alpha * r0, q1 + alpha * r1, q2 + alpha * r2),
        rate=(v0 + k * r0, v1 + k * r1, v2 + k * r2),
        time=t,
        yaw=yaw,
    )


def _predicted(track: Track, tc: float, age: float) -> tuple[float, float, float]:
    """The track's value moved on by `age` s, if it is as of this frame (tc), else held."""
    x0, x1, x2 = track.value
    if track.time != tc:
        return (x0, x1, x2)
    v0, v1, v2 = track.rate
    return (x0 + age * v0, x1 + age * v1, x2 + age * v2)


class Estimator:
    """Turns mocap frames into `SystemState`s; `step` is pure."""

    def __init__(
        self, params: EstimatorParams, body_names: Sequence[str] = ("bar", "uav1", "uav2")
    ):
        if len(body_names) != 3:
            raise ValueError("body_names must be (bar, uav1, uav2)")
        axis = params.bar_axis.strip().lower()
        sign = -1.0 if axis.startswith("-") else 1.0
        key = axis.lstrip("+-")
        if key not in _AXES:
            raise ValueError(f"bar_axis {params.bar_axis!r} is not one of x, y, z, -x, -y, -z")
        if params.velocity_cutoff_hz <= 0.0 or params.max_gap <= 0.0:
            raise ValueError("velocity_cutoff_hz and max_gap must be positive")
        self.params = params
        self.body_names = tuple(body_names)
        self._axis_index = _AXES[key]
        self._axis_sign = sign
        self._d = tuple(float(d) for d in params.attachments)

    def initial_state(self) -> EstimatorState:
        """Nothing seen yet."""
        return EstimatorState(positions=(None, None, None), attitude=None)

    def step(
        self, state: EstimatorState, frame: PoseFrame, t: float
    ) -> tuple[EstimatorState, SystemState]:
        """Fold one frame in and return the estimate at loop time t (s)."""
        cutoff = self.params.velocity_cutoff_hz
        tc = frame.capture_time
        tracks = list(state.positions)
        attitude = state.attitude
        bodies = frame.bodies
        for k, name in enumerate(self.body_names):
            if k < len(bodies) and bodies[k].name == name:
                pose = bodies[k]  # the usual case: the frame carries the bodies in our order
            else:
                try:
                    pose = frame.body(name)
                except KeyError:
                    continue
            if not pose.valid:
                continue
            pos = np.asarray(pose.position, dtype=float).tolist()
            quat = np.asarray(pose.orientation, dtype=float).tolist()
            if not all(map(math.isfinite, pos)) or not all(map(math.isfinite, quat)):
                continue
            qx, qy, qz, qw = quat
            qq = qx * qx + qy * qy + qz * qz + qw * qw
            if qq == 0.0:
                continue
            nq = math.sqrt(qq)
            quat = (qx / nq, qy / nq, qz / nq, qw / nq)
            yaw = yaw_of_quat(quat)
            tracks[k] = _update(tracks[k], pos, tc, yaw, cutoff)
            if k == 0:
                n_meas = quat_axis(quat, self._axis_index, self._axis_sign)
                attitude = _update(attitude, n_meas, tc, yaw, cutoff)
        new_state = EstimatorState(positions=tuple(tracks), attitude=attitude)
        return new_state, self._output(new_state, frame, t)

    def _output(self, state: EstimatorState, frame: PoseFrame, t: float) -> SystemState:
        tracks: tuple[Any, ...] = state.positions  # Track, once none is None (below)
        if any(tr is None for tr in tracks) or state.attitude is None:
            nan3 = np.full(3, np.nan)
            return SystemState(
                t=t,
                capture_time=frame.capture_time,
                p=nan3,
                v=nan3,
                n=nan3,
                omega=nan3,
                p_uav=np.full((2, 3), np.nan),
                v_uav=np.full((2, 3), np.nan),
                yaw_uav=np.full(2, np.nan),
                cable_dirs=np.full((2, 3), np.nan),
                valid=False,
            )
        age = max(t - frame.capture_time, 0.0) if self.params.latency_compensation else 0.0
        tc = frame.capture_time
        # only estimates as of this frame are predicted; a held (lost) body is not extrapolated
        p, p1, p2 = (_predicted(tr, tc, age) for tr in tracks)
        att: Any = state.attitude
        a0, a1, a2 = _predicted(att, tc, age)
        na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        n0, n1, n2 = a0 / na, a1 / na, a2 / na
        r0, r1, r2 = att.rate
        c = n0 * r0 + n1 * r1 + n2 * r2
        d0, d1, d2 = r0 - n0 * c, r1 - n1 * c, r2 - n2 * c  # tangent part of dn/dt
        omega = (n1 * d2 - n2 * d1, n2 * d0 - n0 * d2, n0 * d1 - n1 * d0)  # n x dn/dt
        cables = []
        for pv, d in ((p1, self._d[0]), (p2, self._d[1])):
            e0, e1, e2 = pv[0] - (p[0] + d * n0), pv[1] - (p[1] + d * n1), pv[2] - (p[2] + d * n2)
            ne = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            cables.append((e0 / ne, e1 / ne, e2 / ne))
        max_gap = self.params.max_gap
        valid = all(tc - tr.time <= max_gap for tr in tracks)
        return SystemState(
            t=t,
            capture_time=tc,
            p=np.array(p),
            v=np.array(tracks[0].rate),
            n=np.array((n0, n1, n2)),
            omega=np.array(omega),
            p_uav=np.array((p1, p2)),
            v_uav=np.array((tracks[1].rate, tracks[2].rate)),
            yaw_uav=np.array((tracks[1].yaw, tracks[2].yaw)),
            cable_dirs=np.array(cables),
            valid=valid,
        )
