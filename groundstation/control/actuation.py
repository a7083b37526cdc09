"""Force -> RC_CHANNELS_OVERRIDE: the inverse of ArduCopter's STABILIZE stick handling.

A controller commands each vehicle's propeller force u_i (P&D (6), (10)-(11), (43); N,
world frame z up). STABILIZE takes lean-angle targets from the roll/pitch sticks and a
throttle from the throttle stick (sitl/model/arducopter.py models that, citing the ArduPilot files);
this module computes the sticks whose steady-state thrust is u_i, up to the 1 us PWM
quantisation. Yaw is left at trim (yaw rate 0: heading held). See docs/actuation.md.

Saturation (documented in docs/actuation.md):
- tilt: a force leaning more than ANGLE_MAX from vertical keeps its azimuth and its vertical
  component; the tilt is reduced to ANGLE_MAX (so the horizontal part shrinks).
- vertical component <= 0 (the thrust cannot point down): level sticks, zero throttle.
- throttle: the motor throttle is clamped to [0, 1] (thrust magnitude reduced along the
  already chosen direction).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from groundstation.signals import RC_CHANNEL_COUNT, RcCommand
from sitl.model.arducopter import (
    PWM_IGNORE,
    PWM_RELEASE,
    PWM_RELEASE_HIGH,
    ArduCopterParams,
    RcChannelMap,
    hover_expo,
    lean_angles,
    norm_input_dz,
    pilot_desired_throttle,
    throttle_control_in,
    throttle_control_mid,
)

__all__ = [
    "Actuation",
    "force_to_channels",
    "level_channels",
    "release_channels",
    "stick_to_pwm",
    "throttle_to_pwm",
]

_THROTTLE_RANGE = 1000


def _round(x: float) -> int:
    """Round half away from zero (not to even), so PWM offsets are symmetric about trim."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def stick_to_pwm(v: float, ch: RcChannelMap) -> int:
    """PWM (us) of a normalised angle stick v in [-1, 1]: the inverse of norm_input_dz.

    v > 0 maps to (trim + dz, max], v < 0 to [min, trim - dz), and |v| under half a us past
    the dead zone to trim; reversed channels mirror. Rounded to the nearest us, so
    |norm_input_dz(pwm) - v| <= 0.5 / (max - trim - dz) (and likewise below trim).
    """
    v = float(v)
    v = -1.0 if v < -1.0 else 1.0 if v > 1.0 else v  # = min(max(v, -1), 1)
    if ch.reversed:
        v = -v
    lo, hi = ch.trim - ch.dead_zone, ch.trim + ch.dead_zone
    k = v * ((ch.max - hi) if v > 0.0 else (lo - ch.min))  # us beyond the dead zone's edge
    if abs(k) < 0.5:
        return ch.trim  # rounds to the edge, which reads as 0 too: send trim
    r = (hi if v > 0.0 else lo) + _round(k)
    return ch.min if r < ch.min else ch.max if r > ch.max else r


def _inverse_expo(p: float, e: float) -> float:
    """x in [0, 1] with (1 - e) x + e x^3 = p (monotone for e in [-0.5, 1]).

    Newton's method from x = p (exact for e = 0): the cubic is convex (e > 0) or concave
    (e < 0) on [0, 1], so after the first step the iterates approach the root from one side;
    they stop when the step is below round-off. Bisection if the slope vanishes (e = 1 at 0).
    """
    x = p
    for _ in range(40):
        slope = (1.0 - e) + 3.0 * e * x * x
        if slope <= 0.0:
            return _bisect_expo(p, e)
        dx = ((1.0 - e) * x + e * x * x * x - p) / slope
        x -= dx
        x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
        if abs(dx) <= 1e-15:
            return x
    return _bisect_expo(p, e)


def _bisect_expo(p: float, e: float) -> float:
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (1.0 - e) * mid + e * mid**3 < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _wire(r: int, ch: RcChannelMap) -> int:
    return ch.min + ch.max - r if ch.reversed else r


def _throttle_pwm(
    throttle: float,
    params: ArduCopterParams,
    expo: float,
    mid: int,
    forward: Callable[[int], float],
) -> int:
    """throttle_to_pwm with the hover expo, mid-stick control_in and the forward map
    (wire-side PWM r -> pilot throttle) given."""
    ch = params.throttle
    p = float(throttle)
    p = 0.0 if p < 0.0 else 1.0 if p > 1.0 else p
    if p <= 0.0:
        return _wire(ch.min, ch)
    x = _inverse_expo(p, expo)
    tc = 2.0 * x * mid if x < 0.5 else mid + (x - 0.5) * 2.0 * (_THROTTLE_RANGE - mid)
    low = ch.min + ch.dead_zone
    r0 = low + tc * (ch.max - low) / _THROTTLE_RANGE
    best, err = ch.min, math.inf
    for r in range(max(math.floor(r0) - 1, ch.min), min(math.ceil(r0) + 1, ch.max) + 1):
        e = abs(forward(r) - p)
        if e < err:  # the first of equals, as min()
            best, err = r, e
    return _wire(best, ch)


def throttle_to_pwm(throttle: float, params: ArduCopterParams) -> int:
    """Throttle-stick PWM (us) whose pilot throttle (get_pilot_desired_throttle, before any
    angle boost) is nearest `throttle` in [0, 1].

    Inverts the hover expo, the piecewise-linear mid-stick scaling and pwm_to_range_dz, then
    picks the best of the neighbouring integer PWMs with the forward map (the integer
    control_in truncation makes a plain rounding off by up to one step).
    """
    ch = params.throttle

    def forward(r: int) -> float:
        return pilot_desired_throttle(throttle_control_in(_wire(r, ch), ch), params)

    return _throttle_pwm(
        throttle, params, hover_expo(params.hover_throttle), throttle_control_mid(ch), forward
    )


class _ThrottleMap:
    """`throttle_to_pwm` of one vehicle with its forward map tabulated (the same numbers)."""

    def __init__(self, params: ArduCopterParams) -> None:
        ch = params.throttle
        self.params = params
        self.expo = hover_expo(params.hover_throttle)
        self.mid = throttle_control_mid(ch)
        table = [
            pilot_desired_throttle(throttle_control_in(_wire(r, ch), ch), params)
            for r in range(ch.min, ch.max + 1)
        ]
        lo = ch.min
        self.forward: Callable[[int], float] = lambda r: table[r - lo]

    def __call__(self, throttle: float) -> int:
        return _throttle_pwm(throttle, self.params, self.expo, self.mid, self.forward)


def force_to_channels(
    force: np.ndarray,
    heading: float,
    params: ArduCopterParams,
    thrust_factor_estimate: float = 1.0,
) -> tuple[int, ...]:
    """The 18 RC_CHANNELS_OVERRIDE values (integer us) that make a STABILIZE vehicle thrust
    `force`.

    force: (3,) N, world frame z up.  heading: the vehicle's yaw in the world (rad, about +z
    from +x, from mocap).  thrust_factor_estimate: the thrust a given throttle delivers
    relative to a full battery (1.0 = full; the integral of (43) absorbs the rest).
    Roll/pitch/throttle per the channel map, yaw at trim; other channels 1-8 are 65535
    ("leave alone"), 9-18 are 0 ("ignore").

    Method: in the heading frame (forward f, right r, up e3) the thrust direction is
    (tx, ty, 1) / |(tx, ty, 1)| with tx = f.u / u_z, ty = r.u / u_z, exactly the horizontal
    thrust components of rc_input_to_roll_pitch_rad; so pitch_in = -atan(tx) / ANGLE_MAX,
    roll_in = atan(ty) / ANGLE_MAX. |(tx, ty)| is limited to tan(ANGLE_MAX) (vertical kept).
    The motor throttle is |thrust| / (thrust_max * thrust_factor_estimate), clamped to
    [0, 1], times cos(tilt) when ANGLE_BOOST is on, then through throttle_to_pwm.
    """
    u = np.asarray(force, dtype=float).reshape(3).tolist()
    return _channels(
        u, heading, params, thrust_factor_estimate, partial(throttle_to_pwm, params=params)
    )


def _channels(
    u: Sequence[float],
    heading: float,
    params: ArduCopterParams,
    thrust_factor_estimate: float,
    throttle_pwm: Callable[[float], int],
) -> tuple[int, ...]:
    """force_to_channels of a plain-float force, with the throttle map given."""
    u0, u1, up = u
    if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(up)):
        raise ValueError(f"force must be finite, got {list(u)}")
    if thrust_factor_estimate <= 0.0:
        raise ValueError(f"thrust_factor_estimate must be positive, got {thrust_factor_estimate}")
    c, s = math.cos(heading), math.sin(heading)
    fwd = c * u0 + s * u1
    right = s * u0 - c * u1

    if up > 0.0:
        tx, ty = fwd / up, right / up
        limit = math.tan(params.angle_max)
        n = math.hypot(tx, ty)
        if n > limit:
            tx, ty = tx * limit / n, ty * limit / n
        thrust = up * math.sqrt(1.0 + tx * tx + ty * ty)
    else:
        tx = ty = thrust = 0.0

    a = params.angle_max
    pwm_roll = stick_to_pwm(math.atan(ty) / a, params.roll)
    pwm_pitch = stick_to_pwm(-math.atan(tx) / a, params.pitch)

    # The tilt the vehicle will actually target (after quantisation) sets the boost.
    roll, pitch = lean_angles(
        norm_input_dz(pwm_roll, params.roll), norm_input_dz(pwm_pitch, params.pitch), a
    )
    motor = thrust / (params.thrust_max * thrust_factor_estimate)
    motor = 1.0 if motor > 1.0 else motor  # = min(motor, 1)
    pilot = motor * math.cos(roll) * math.cos(pitch) if params.angle_boost else motor
    pwm_thr = throttle_pwm(pilot)

    out = [PWM_IGNORE] * 8 + [PWM_RELEASE] * (RC_CHANNEL_COUNT - 8)
    out[params.roll.channel - 1] = pwm_roll
    out[params.pitch.channel - 1] = pwm_pitch
    out[params.throttle.channel - 1] = pwm_thr
    out[params.yaw.channel - 1] = params.yaw.trim
    return tuple(out)


def level_channels(params: ArduCopterParams, pilot_throttle: float = 0.0) -> tuple[int, ...]:
    """The 18 override values of level sticks: roll, pitch and yaw at trim, the throttle stick
    where the pilot throttle is `pilot_throttle` (0 = RCx_MIN, the stick low; the vehicle's
    MOT_THST_HOVER = mid stick). What the flight streams while no force is commanded: before
    arming (throttle low), through the arming delay, and while LAND brings the vehicles down
    (mid stick: LAND ignores it, STABILIZE hovers on it until the mode change arrives)."""
    out = [PWM_IGNORE] * 8 + [PWM_RELEASE] * (RC_CHANNEL_COUNT - 8)
    for ch in (params.roll, params.pitch, params.yaw):
        out[ch.channel - 1] = ch.trim
    out[params.throttle.channel - 1] = throttle_to_pwm(pilot_throttle, params)
    return tuple(out)


def release_channels() -> tuple[int, ...]:
    """An override that hands every channel back to the receiver: 0 on channels 1-8,
    65534 (UINT16_MAX - 1) on 9-18 (MAVLink RC_CHANNELS_OVERRIDE; docs/protocols.md)."""
    return (PWM_RELEASE,) * 8 + (PWM_RELEASE_HIGH,) * (RC_CHANNEL_COUNT - 8)


class Actuation:
    """The loop's Actuation stage: ControlOutput.force -> one RcCommand per vehicle.

    vehicles: each vehicle's ArduCopterParams, in vehicle order (0 = uav1).
    names: the vehicles' names, as the links know them.
    """

    def __init__(
        self, vehicles: Sequence[ArduCopterParams], names: Sequence[str] = ("uav1", "uav2")
    ) -> None:
        if len(vehicles) != len(names):
            raise ValueError(f"{len(vehicles)} vehicle params for {len(names)} names")
        self._vehicles = tuple(vehicles)
        self._names = tuple(names)
        self._throttle = tuple(_ThrottleMap(v) for v in self._vehicles)

    @property
    def names(self) -> tuple[str, ...]:
        """The vehicles' names, in vehicle order."""
        return self._names

    def command(
        self,
        t: float,
        force: np.ndarray,
        headings: np.ndarray,
        thrust_factor_estimate: Sequence[float] | None = None,
    ) -> tuple[RcCommand, ...]:
        """One RcCommand per vehicle at loop time t (s).

        force: (n, 3) N, world frame.  headings: (n,) rad (SystemState.yaw_uav).
        thrust_factor_estimate: (n,) optional battery estimates (default 1.0 each).
        """
        n = len(self._vehicles)
        f = np.asarray(force, dtype=float).reshape(n, 3).tolist()
        h = np.asarray(headings, dtype=float).reshape(n).tolist()
        k = (
            [1.0] * n
            if thrust_factor_estimate is None
            else list(map(float, thrust_factor_estimate))
        )
        return tuple(
            RcCommand(
                t=t,
                vehicle=self._names[i],
                channels=_channels(f[i], h[i], self._vehicles[i], k[i], self._throttle[i]),
            )
            for i in range(n)
        )
