"""Mission targets -> smooth bar set-points (p*, n*) of P&D Remark 1.

A mission is a time-ordered list of `Target`s. The first one holds from t = 0; every later
one starts a transition at its time that moves p* along a straight line and turns n* about
world z by the shortest angle, both on one minimum-jerk (quintic) profile

    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,   tau = (t - t0) / T in [0, 1],

with zero velocity and acceleration at both ends. The profile's peak rate is 15/8 at
tau = 1/2, so the duration

    T = max(15/8 |dp| / max_speed, 15/8 |dpsi| / max_yaw_rate, min_duration)

keeps the speed below max_speed and the yaw rate below max_yaw_rate. A step in n* would
excite the lightly damped bar-yaw mode and a step in p* slams every saturation of (10)
(docs/errata.md, "properties"); this is why set-points move smoothly.

A target that comes before the previous transition has ended starts when that one ends
(transitions are queued, never blended into each other), so p* and its velocity stay
continuous. Everything here is a pure function of t and the mission.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.signals import Setpoint
from mocap.geometry import rotate_z

__all__ = [
    "PEAK_RATE_FACTOR",
    "PlannedSetpoints",
    "SetpointRate",
    "Target",
    "Transition",
    "TransitionLimits",
    "minimum_jerk",
    "plan",
    "setpoint_at",
    "setpoint_rate_at",
]

PEAK_RATE_FACTOR = 15.0 / 8.0
"""max over tau of ds/dtau for the quintic minimum-jerk profile."""

_HORIZONTAL_TOL = 1e-6


@dataclass(frozen=True)
class Target:
    """One mission target.

    t: s, when the transition to this target starts.  position: bar position p* (m, world
    frame), or None to keep the previous one.  direction: bar attitude n* (horizontal, any
    non-zero length; it is normalised), or None to keep the previous one.
    """

    t: float
    position: tuple[float, float, float] | None
    direction: tuple[float, float, float] | None


@dataclass(frozen=True)
class TransitionLimits:
    """max_speed: m/s, peak speed of p*.  max_yaw_rate: rad/s, peak turn rate of n*.
    min_duration: s, shortest transition (also for a target that changes nothing)."""

    max_speed: float
    max_yaw_rate: float
    min_duration: float


@dataclass(frozen=True)
class SetpointRate:
    """Time derivative of a `Setpoint`: v (3,) m/s = dp*/dt, n_dot (3,) 1/s = dn*/dt."""

    t: float
    v: np.ndarray
    n_dot: np.ndarray


@dataclass(frozen=True)
class Transition:
    """One planned move, starting at t0 and lasting `duration` s: p* from p0 to p1 (m),
    n* from n0 to n1 (horizontal unit vectors) by the signed turn dyaw (rad) about e3."""

    t0: float
    duration: float
    p0: np.ndarray
    p1: np.ndarray
    n0: np.ndarray
    n1: np.ndarray
    dyaw: float


def minimum_jerk(tau: float) -> tuple[float, float]:
    """s(tau) and ds/dtau of the quintic blend, tau clipped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    return s, ds


def _unit_horizontal(direction: tuple[float, float, float]) -> np.ndarray:
    d = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"target direction {direction!r} is not a non-zero vector")
    if abs(d[2]) > _HORIZONTAL_TOL * norm:
        raise ValueError(f"target direction {direction!r} is not horizontal (Remark 1)")
    return np.array([d[0], d[1], 0.0]) / math.hypot(d[0], d[1])


def _shortest(dyaw: float) -> float:
    """Wrap an angle difference to (-pi, pi] (a half turn goes counter-clockwise)."""
    w = math.remainder(dyaw, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def plan(targets: Sequence[Target], limits: TransitionLimits) -> tuple[Transition, ...]:
    """The transitions a mission implies (the first target is the initial set-point and is
    returned as a zero-length move at t = 0)."""
    if not targets:
        raise ValueError("a mission needs at least one target")
    if limits.max_speed <= 0.0 or limits.max_yaw_rate <= 0.0 or limits.min_duration < 0.0:
        raise ValueError(f"invalid transition limits {limits!r}")
    first = targets[0]
    if first.position is None or first.direction is None:
        raise ValueError("the first target must give both position and direction")
    p = np.asarray(first.position, dtype=float)
    n = _unit_horizontal(first.direction)
    out = [Transition(0.0, 0.0, p, p, n, n, 0.0)]
    t_free = 0.0
    t_prev = first.t
    for tg in targets[1:]:
        if tg.t < t_prev:
            raise ValueError("targets must be in time order")
        t_prev = tg.t
        p1 = p if tg.position is None else np.asarray(tg.position, dtype=float)
        n1 = n if tg.direction is None else _unit_horizontal(tg.direction)
        dyaw = _shortest(math.atan2(n1[1], n1[0]) - math.atan2(n[1], n[0]))
        duration = max(
            PEAK_RATE_FACTOR * float(np.linalg.norm(p1 - p)) / limits.max_speed,
            PEAK_RATE_FACTOR * abs(dyaw) / limits.max_yaw_rate,
            limits.min_duration,
        )
        t0 = max(tg.t, t_free)
        out.append(Transition(t0, duration, p, p1, n, n1, dyaw))
        t_free = t0 + duration
        p, n = p1, n1
    return tuple(out)


class PlannedSetpoints:
    """The set-point of planned transitions as a function of time: plan once, evaluate every
    tick (what `setpoint_at` and `setpoint_rate_at` do after planning). A finished
    transition's arrays are built once and shared, read-only, by every tick after its end."""

    def __init__(self, transitions: Sequence[Transition]) -> None:
        if not transitions:
            raise ValueError("no transitions")
        self.transitions = tuple(transitions)
        self._t0 = [tr.t0 for tr in self.transitions]  # non-decreasing (queued transitions)
        self._floats = [
            (
                tr.t0,
                tr.duration,
                tuple(float(a) for a in tr.p0),
                tuple(float(a) for a in tr.p1),
                tuple(float(a) for a in tr.n0),
                tuple(float(a) for a in tr.n1),
                float(tr.dyaw),
            )
            for tr in self.transitions
        ]
        self._settled = [_arrays(1.0, 0.0, *f[2:]) for f in self._floats]
        for arrays in self._settled:
            for a in arrays:
                a.flags.writeable = False

    def _values(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """p*, n*, dp*/dt, dn*/dt at t, from the last transition that has started by t (the
        first one before that)."""
        k = max(bisect_right(self._t0, t, 1) - 1, 0)
        t0, duration, p0, p1, n0, n1, dyaw = self._floats[k]
        if duration <= 0.0 or t >= t0 + duration:  # _blend's (1, 0): the arrays built once
            return self._settled[k]
        s, s_dot = _blend(t, t0, duration)
        return _arrays(s, s_dot, p0, p1, n0, n1, dyaw)

    def at(self, t: float) -> Setpoint:
        """As `setpoint_at`."""
        p, n, _, _ = self._values(t)
        return Setpoint(t, p, n)

    def rate_at(self, t: float) -> SetpointRate:
        """As `setpoint_rate_at`."""
        _, _, v, n_dot = self._values(t)
        return SetpointRate(t, v, n_dot)

    def setpoint(self, t: float) -> Setpoint:
        """The set-point at t with its rate (`at` and `rate_at` in one)."""
        p, n, v, n_dot = self._values(t)
        return Setpoint(t, p, n, v, n_dot)


def _arrays(
    s: float,
    s_dot: float,
    p0: Sequence[float],
    p1: Sequence[float],
    n0: Sequence[float],
    n1: Sequence[float],
    dyaw: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """p*, n*, dp*/dt, dn*/dt of a transition at blend s, ds/dt = s_dot (1/s); at s >= 1 its
    target's values exactly. dn*/dt = (dyaw ds/dt) e3 x n*."""
    n = rotate_z(n0, s * dyaw)
    k = s_dot * dyaw
    v = (s_dot * (p1[0] - p0[0]), s_dot * (p1[1] - p0[1]), s_dot * (p1[2] - p0[2]))
    n_dot = (k * -n[1], k * n[0], k * 0.0)
    if s >= 1.0:
        return np.array(p1), np.array(n1), np.array(v), np.array(n_dot)
    p = (p0[0] + s * (p1[0] - p0[0]), p0[1] + s * (p1[1] - p0[1]), p0[2] + s * (p1[2] - p0[2]))
    return np.array(p), np.array(n), np.array(v), np.array(n_dot)


def _blend(t: float, t0: float, duration: float) -> tuple[float, float]:
    """(s, ds/dt) at t of a transition starting at t0."""
    if duration <= 0.0 or t >= t0 + duration:
        return 1.0, 0.0
    s, ds = minimum_jerk((t - t0) / duration)
    return s, ds / duration


def setpoint_at(t: float, targets: Sequence[Target], limits: TransitionLimits) -> Setpoint:
    """The set-point (p*, n*) at time t (s); n* is a horizontal unit vector. A finished
    transition returns its target's values exactly."""
    return PlannedSetpoints(plan(targets, limits)).at(t)


def setpoint_rate_at(t: float, targets: Sequence[Target], limits: TransitionLimits) -> SetpointRate:
    """dp*/dt and dn*/dt at time t: dn*/dt = (dyaw/dt) e3 x n*."""
    return PlannedSetpoints(plan(targets, limits)).rate_at(t)
