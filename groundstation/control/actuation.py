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

The numbers are one kernel (sitl/kernels.py), `actuation_kernel` on `vehicle_pwms`, compiled:
`Actuation.command` calls it for every vehicle at once, `force_to_channels` for one;
`throttle_to_pwm` and `stick_to_pwm` are its parts, compiled too.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from groundstation.signals import RC_CHANNEL_COUNT, RcCommand
from sitl.kernels import compiled, freeze
from sitl.model.arducopter import (
    PWM_IGNORE,
    PWM_RELEASE,
    PWM_RELEASE_HIGH,
    ArduCopterParams,
    RcChannelMap,
    default_arducopter_params,
    hover_expo,
    lean_angles,
    norm_input_dz,
    pilot_desired_throttle,
    throttle_control_in,
    throttle_control_mid,
)

__all__ = [
    "Actuation",
    "actuation_kernel",
    "compiled_actuation_kernel",
    "compiled_stick_pwm",
    "compiled_throttle_pwm",
    "force_to_channels",
    "level_channels",
    "release_channels",
    "stick_to_pwm",
    "throttle_to_pwm",
    "vehicle_constants",
    "vehicle_pwms",
    "vehicle_tables",
]

_THROTTLE_RANGE = 1000

# One vehicle's constants, packed once (`vehicle_constants`): the roll, pitch and throttle
# channels at these offsets, 5 entries each (`_channel_constants`), then 12 scalars.
_ROLL, _PITCH, _THROTTLE = 0, 5, 10
# rows of a vehicle's table (`vehicle_tables`), indexed by PWM - RCx_MIN
_FORWARD, _ROLL_IN, _PITCH_IN = 0, 1, 2
_WARM_UP = default_arducopter_params(30.0, 0.5)  # a vehicle to call the compiled kernel on


def _round(x: float) -> int:
    """Round half away from zero (not to even), so PWM offsets are symmetric about trim."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _stick_pwm(v: float, c: np.ndarray, base: int) -> int:
    """`stick_to_pwm` of the channel at c[base:base + 5] (`vehicle_constants`)."""
    lo, trim_, hi, reversed_, dead_zone = c[base : base + 5]
    lo_pwm, trim, hi_pwm, dz = int(lo), int(trim_), int(hi), int(dead_zone)
    v = -1.0 if v < -1.0 else 1.0 if v > 1.0 else v  # = min(max(v, -1), 1)
    if reversed_ != 0.0:
        v = -v
    lo, hi = trim - dz, trim + dz
    k = v * ((hi_pwm - hi) if v > 0.0 else (lo - lo_pwm))  # us beyond the dead zone's edge
    if abs(k) < 0.5:
        return trim  # rounds to the edge, which reads as 0 too: send trim
    r = (hi if v > 0.0 else lo) + _round(k)
    return lo_pwm if r < lo_pwm else hi_pwm if r > hi_pwm else r


def stick_to_pwm(v: float, ch: RcChannelMap) -> int:
    """PWM (us) of a normalised angle stick v in [-1, 1]: the inverse of norm_input_dz.

    v > 0 maps to (trim + dz, max], v < 0 to [min, trim - dz), and |v| under half a us past
    the dead zone to trim; reversed channels mirror. Rounded to the nearest us, so
    |norm_input_dz(pwm) - v| <= 0.5 / (max - trim - dz) (and likewise below trim).
    """
    return int(compiled_stick_pwm()(float(v), np.array(_channel_constants(ch)), 0))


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
        if (1.0 - e) * mid + e * math.pow(mid, 3.0) < p:  # = mid**3, and so in numba too
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _throttle_pwm(throttle: float, c: np.ndarray, forward: np.ndarray) -> int:
    """`throttle_to_pwm` with the vehicle's constants and its forward map tabulated
    (forward[r - RCx_MIN]: the pilot throttle of wire-side PWM r)."""
    lo, _, hi, rev, dead_zone = c[_THROTTLE : _THROTTLE + 5]
    _, _, _, _, expo, mid_ = c[15:21]
    lo_pwm, hi_pwm, reversed_ = int(lo), int(hi), rev != 0.0
    p = throttle
    p = 0.0 if p < 0.0 else 1.0 if p > 1.0 else p
    if p <= 0.0:
        return hi_pwm if reversed_ else lo_pwm  # RCx_MIN on the wire
    x = _inverse_expo(p, expo)
    mid = int(mid_)
    tc = 2.0 * x * mid if x < 0.5 else mid + (x - 0.5) * 2.0 * (_THROTTLE_RANGE - mid)
    low = lo_pwm + int(dead_zone)
    r0 = low + tc * (hi_pwm - low) / _THROTTLE_RANGE
    best, err = lo_pwm, math.inf
    for r in range(max(math.floor(r0) - 1, lo_pwm), min(math.ceil(r0) + 1, hi_pwm) + 1):
        e = abs(forward[r - lo_pwm] - p)
        if e < err:  # the first of equals, as min()
            best, err = r, e
    return lo_pwm + hi_pwm - best if reversed_ else best


def throttle_to_pwm(throttle: float, params: ArduCopterParams) -> int:
    """Throttle-stick PWM (us) whose pilot throttle (get_pilot_desired_throttle, before any
    angle boost) is nearest `throttle` in [0, 1].

    Inverts the hover expo, the piecewise-linear mid-stick scaling and pwm_to_range_dz, then
    picks the best of the neighbouring integer PWMs with the forward map (the integer
    control_in truncation makes a plain rounding off by up to one step).
    """
    c, tables = _vehicle_arrays(params)
    return int(compiled_throttle_pwm()(float(throttle), c[0], tables[0, _FORWARD]))


def vehicle_pwms(
    c: np.ndarray,
    tables: np.ndarray,
    u0: float,
    u1: float,
    up: float,
    heading: float,
    k: float,
) -> tuple[int, int, int]:
    """(roll, pitch, throttle) PWM (us) of the force (u0, u1, up) at `heading` with thrust
    factor estimate k > 0 (`force_to_channels`) on one vehicle's `vehicle_constants` and
    `vehicle_tables`."""
    a, limit, thrust_max, boost = c[15:19]
    cs, sn = math.cos(heading), math.sin(heading)
    fwd = cs * u0 + sn * u1
    right = sn * u0 - cs * u1

    if up > 0.0:
        tx, ty = fwd / up, right / up
        n = math.hypot(tx, ty)
        if n > limit:
            tx, ty = tx * limit / n, ty * limit / n
        thrust = up * math.sqrt(1.0 + tx * tx + ty * ty)
    else:
        tx = ty = thrust = 0.0

    pwm_roll = _stick_pwm(math.atan(ty) / a, c, _ROLL)
    pwm_pitch = _stick_pwm(-math.atan(tx) / a, c, _PITCH)

    # The tilt the vehicle will actually target (after quantisation) sets the boost.
    roll_in = tables[_ROLL_IN][pwm_roll - int(c[_ROLL])]  # norm_input_dz (c[_ROLL]: RCx_MIN)
    pitch_in = tables[_PITCH_IN][pwm_pitch - int(c[_PITCH])]
    roll, pitch = lean_angles(roll_in, pitch_in, a)
    motor = thrust / (thrust_max * k)
    motor = 1.0 if motor > 1.0 else motor  # = min(motor, 1)
    pilot = motor * math.cos(roll) * math.cos(pitch) if boost != 0.0 else motor
    return pwm_roll, pwm_pitch, _throttle_pwm(pilot, c, tables[_FORWARD])


def _fill_override(row: np.ndarray, c: np.ndarray, pwms: tuple[int, int, int]) -> None:
    """The 18 override values into row: the roll, pitch, throttle PWMs per the channel map,
    yaw at trim; other channels 1-8 are 65535 ("leave alone"), 9-18 are 0 ("ignore")."""
    ch_roll, ch_pitch, ch_throttle, ch_yaw, yaw_trim = c[21:26]
    for j in range(RC_CHANNEL_COUNT):
        row[j] = PWM_IGNORE if j < 8 else PWM_RELEASE
    row[int(ch_roll)] = pwms[0]
    row[int(ch_pitch)] = pwms[1]
    row[int(ch_throttle)] = pwms[2]
    row[int(ch_yaw)] = int(yaw_trim)


def actuation_kernel(
    out: np.ndarray, c: np.ndarray, tables: np.ndarray, force: np.ndarray, headings: np.ndarray,
    k: np.ndarray,
) -> int:  # fmt: skip
    """out[i] = vehicle i's 18 override values (`vehicle_pwms`, `_fill_override`), or
    out[i, 0] = -1 where its force or heading is not finite or its k not positive; returns
    how many those are. c: (n, 26), tables: (n, 3, L), force: (n, 3), headings, k: (n,)."""
    refused = 0
    for i in range(out.shape[0]):
        u0, u1, up, h, ki = force[i, 0], force[i, 1], force[i, 2], headings[i], k[i]
        ok = math.isfinite(u0) and math.isfinite(u1) and math.isfinite(up)
        if not (ok and math.isfinite(h) and math.isfinite(ki) and ki > 0.0):
            out[i, 0] = -1
            refused += 1
        else:
            _fill_override(out[i], c[i], vehicle_pwms(c[i], tables[i], u0, u1, up, h, ki))
    return refused


def _refusal(force: Sequence[float], heading: float, k: float) -> ValueError:
    """The error of an input `actuation_kernel` refuses."""
    u = [float(a) for a in force]
    if not all(math.isfinite(a) for a in u):
        return ValueError(f"force must be finite, got {u}")
    if not (math.isfinite(k) and k > 0.0):
        return ValueError(f"thrust_factor_estimate must be positive, got {k}")
    return ValueError(f"heading must be finite, got {heading}")


@functools.cache
def _compiled_parts() -> tuple[Callable[..., int], Callable[..., int]]:
    """The compiled `_stick_pwm` and `_throttle_pwm`."""
    expo = compiled(_inverse_expo, _bisect_expo=compiled(_bisect_expo))
    stick = compiled(_stick_pwm, _round=compiled(_round))
    return stick, compiled(_throttle_pwm, _inverse_expo=expo)


@functools.cache
def compiled_actuation_kernel() -> Callable[..., Any]:
    """`actuation_kernel` compiled by numba (cached on disk across runs) and frozen on the
    loop's argument types (`sitl.kernels.freeze`): compiled or loaded when the first
    `Actuation` is built (or the flight's kernels are warmed), never at a tick."""
    stick, throttle = _compiled_parts()
    pwms = compiled(
        vehicle_pwms, _stick_pwm=stick, _throttle_pwm=throttle, lean_angles=compiled(lean_angles)
    )
    kernel = compiled(actuation_kernel, vehicle_pwms=pwms, _fill_override=compiled(_fill_override))
    c, tables = _vehicle_arrays(_WARM_UP)
    force, ones = np.array([[0.0, 0.0, 10.0]]), np.ones(1)
    out = np.empty((1, RC_CHANNEL_COUNT), dtype=np.int64)
    return freeze(kernel, out, c, tables, force, ones, ones)


@functools.cache
def compiled_throttle_pwm() -> Callable[..., int]:
    """`throttle_to_pwm`'s kernel (throttle, vehicle constants (26,), forward table (L,)),
    compiled and frozen (`level_channels` runs it in flight)."""
    c, tables = _vehicle_arrays(_WARM_UP)
    return freeze(_compiled_parts()[1], 0.5, c[0], tables[0, _FORWARD], outputs=0)


@functools.cache
def compiled_stick_pwm() -> Callable[..., int]:
    """`stick_to_pwm`'s kernel (v, channel constants (5,), 0), compiled."""
    return _compiled_parts()[0]


def _channel_constants(ch: RcChannelMap) -> list[float]:
    return [ch.min, ch.trim, ch.max, float(ch.reversed), ch.dead_zone]


def vehicle_constants(params: ArduCopterParams) -> list[float]:
    """The numbers `vehicle_pwms` needs of one vehicle, as floats, in the order the kernels
    unpack them: the roll, pitch and throttle channels (min, trim, max, reversed, dead zone
    each), ANGLE_MAX, its tangent, thrust_max, angle boost, the hover expo, the throttle's
    mid-stick control_in, the roll, pitch, throttle and yaw channel indices and the yaw
    trim."""
    return [
        *_channel_constants(params.roll),
        *_channel_constants(params.pitch),
        *_channel_constants(params.throttle),
        params.angle_max,
        math.tan(params.angle_max),
        params.thrust_max,
        float(params.angle_boost),
        hover_expo(params.hover_throttle),
        throttle_control_mid(params.throttle),
        params.roll.channel - 1,
        params.pitch.channel - 1,
        params.throttle.channel - 1,
        params.yaw.channel - 1,
        params.yaw.trim,
    ]


def vehicle_tables(params: ArduCopterParams) -> np.ndarray:
    """(3, L): by PWM - RCx_MIN, the pilot throttle of each wire-side throttle PWM (the
    forward map of `throttle_to_pwm`) and norm_input_dz of each roll and pitch PWM; NaN
    past a channel's RCx_MAX."""
    th, ro, pi = params.throttle, params.roll, params.pitch
    wire = [th.min + th.max - r if th.reversed else r for r in range(th.min, th.max + 1)]
    rows = [
        [pilot_desired_throttle(throttle_control_in(r, th), params) for r in wire],
        [norm_input_dz(r, ro) for r in range(ro.min, ro.max + 1)],
        [norm_input_dz(r, pi) for r in range(pi.min, pi.max + 1)],
    ]
    out = np.full((3, max(len(r) for r in rows)), np.nan)
    for j, r in enumerate(rows):
        out[j, : len(r)] = r
    return out


@functools.lru_cache(maxsize=64)
def _vehicle_arrays(params: ArduCopterParams) -> tuple[np.ndarray, np.ndarray]:
    """`vehicle_constants` (1, 26) and `vehicle_tables` (1, 3, L) of one vehicle (read-only)."""
    c = np.array([vehicle_constants(params)], dtype=float)
    tables = vehicle_tables(params)[None, :, :]
    c.flags.writeable = tables.flags.writeable = False
    return c, tables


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
    f = np.asarray(force, dtype=float).reshape(1, 3)
    h, k = np.array([float(heading)]), np.array([float(thrust_factor_estimate)])
    c, tables = _vehicle_arrays(params)
    out = np.empty((1, RC_CHANNEL_COUNT), dtype=np.int64)
    if compiled_actuation_kernel()(out, c, tables, f, h, k):
        raise _refusal(f[0], float(h[0]), float(k[0]))
    return tuple(out[0].tolist())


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

    `command` is `actuation_kernel` compiled by numba: every vehicle in one call, on
    constants and tables packed at construction (3.7 us for two vehicles; as plain Python
    22 us, tests/benchmarks/bench_law.py). A force or heading that is not finite, or a
    thrust factor estimate that is not positive, raises ValueError.
    """

    def __init__(
        self, vehicles: Sequence[ArduCopterParams], names: Sequence[str] = ("uav1", "uav2")
    ) -> None:
        if len(vehicles) != len(names):
            raise ValueError(f"{len(vehicles)} vehicle params for {len(names)} names")
        self._vehicles = tuple(vehicles)
        self._names = tuple(names)
        n = len(self._vehicles)
        self._consts = np.array([vehicle_constants(v) for v in self._vehicles], dtype=float)
        tables = [vehicle_tables(v) for v in self._vehicles]
        width = max((t.shape[1] for t in tables), default=1)
        self._tables = np.full((n, 3, width), np.nan)
        for i, t in enumerate(tables):
            self._tables[i, :, : t.shape[1]] = t
        self._ones = np.ones(n)
        self._shape = (n, 3)
        self._out_shape = (n, RC_CHANNEL_COUNT)
        self._kernel = compiled_actuation_kernel()
        compiled_throttle_pwm()  # `level_channels`' kernel, warmed with this one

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
        f, h = force, headings  # the law's arrays as they are (other kinds: `FrozenKernel`)
        if getattr(f, "shape", None) != self._shape:
            f = np.reshape(force, self._shape)
        if getattr(h, "shape", None) != self._shape[:1]:
            h = np.reshape(headings, self._shape[:1])
        if thrust_factor_estimate is None:
            k = self._ones
        else:
            k = np.array(list(map(float, thrust_factor_estimate)), dtype=float)[: len(h)]
            if k.shape != h.shape:
                raise IndexError(f"{len(k)} thrust factor estimates for {len(h)} vehicles")
        out = np.empty(self._out_shape, dtype=np.int64)
        if self._kernel(out, self._consts, self._tables, f, h, k):
            i = int(np.argmax(out[:, 0] < 0))
            raise _refusal(np.asarray(f[i]).tolist(), float(h[i]), float(k[i]))
        rows: list[Any] = out.tolist()
        names = self._names
        return tuple([RcCommand(t, names[i], tuple(row)) for i, row in enumerate(rows)])
