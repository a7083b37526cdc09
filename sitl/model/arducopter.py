"""ArduCopter-like STABILIZE handling of RC input, thrust curve and battery.

Turns the four RC channels a ground station overrides (roll, pitch, throttle, yaw PWM, us)
into the attitude and thrust targets ArduCopter's STABILIZE mode hands its attitude
controller, and those into a thrust vector in the world frame (z up). The inverse is
`groundstation.control.actuation.force_to_channels`. See docs/actuation.md.

Behaviour reimplemented from ArduPilot's sources (read, not copied):

- ``libraries/RC_Channel/RC_Channel.cpp``: ``norm_input_dz`` (roll, pitch, yaw: dead zone
  around trim, -1..1, sign flipped when reversed), ``pwm_to_range_dz`` (throttle: integer
  0..1000 above ``min + dz``, reversed channels mirrored first), ``get_control_mid``.
- ``ArduCopter/radio.cpp``: ``default_dead_zones`` (20 us roll/pitch/yaw, 30 us throttle),
  throttle range 1000.
- ``ArduCopter/mode.cpp``: ``get_pilot_desired_lean_angles_rad`` (uses ``norm_input_dz``),
  ``get_pilot_desired_throttle`` (the hover expo), ``get_pilot_desired_yaw_rate_rads``.
- ``libraries/AP_Math/control.cpp``: ``rc_input_to_roll_pitch_rad`` (the thrust-vector
  lean-angle mapping; ANGLE_MAX capped at 85 deg, circular limit at tan(angle_limit)).
- ``ArduCopter/mode_stabilize.cpp``: STABILIZE passes ``angle_max`` as both the scale and the
  limit and calls ``set_throttle_out(throttle, apply_angle_boost=true, ...)``.
- ``libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp``: ``get_throttle_boosted``
  (ATC_ANGLE_BOOST, default 1: throttle / cos(tilt), faded out beyond ~84 deg).
- ``libraries/AP_Motors/AP_MotorsMulticopter.cpp`` / ``AP_Motors_Thrust_Linearization.cpp``:
  ``apply_thrust_curve_and_volt_scaling``: MOT_THST_EXPO linearisation, so thrust is
  proportional to the motor throttle; battery compensation only with MOT_BAT_VOLT_MAX > 0
  (off by default, not modelled); ``get_compensation_gain``: the air-density gain
  (`ArduCopterParams.compensation`).

ArduPilot's body frame is NED (x forward, y right, z down); attitude targets here use it.
The world frame is z up with headings about +z from +x (ENU-like), as everywhere else.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sitl.kernels import compiled

__all__ = [
    "PWM_IGNORE",
    "PWM_RELEASE",
    "PWM_RELEASE_HIGH",
    "ArduCopterParams",
    "BatteryParams",
    "RcChannelMap",
    "StabilizeTargets",
    "actuator_root",
    "actuator_thrust",
    "angle_boost",
    "battery_voltage",
    "compiled_stabilize",
    "compiled_thrust",
    "default_arducopter_params",
    "delivered_thrust",
    "hover_expo",
    "is_overridden",
    "lean_angles",
    "norm_input_dz",
    "override_value",
    "pilot_desired_throttle",
    "pilot_throttle",
    "stabilize_constants",
    "stabilize_floats",
    "stabilize_targets",
    "steady_state_force",
    "stick_norm",
    "throttle_control_in",
    "throttle_control_mid",
    "throttle_in",
    "thrust_actuator",
    "thrust_constants",
    "thrust_direction",
    "thrust_direction_floats",
    "thrust_factor",
    "thrust_floats",
    "thrust_fraction",
]

PWM_IGNORE = 65535
"""RC_CHANNELS_OVERRIDE: UINT16_MAX, "leave this channel alone" (channels 1-18)."""
PWM_RELEASE = 0
"""RC_CHANNELS_OVERRIDE: 0, "release to the receiver" on 1-8, "ignore" on 9-18."""
PWM_RELEASE_HIGH = 65534
"""RC_CHANNELS_OVERRIDE: UINT16_MAX - 1, "release to the receiver" on channels 9-18."""

THROTTLE_RANGE = 1000  # ArduCopter/radio.cpp: channel_throttle->set_range(1000)
ANGLE_MAX_CAP = math.radians(85.0)  # AP_Math/control.cpp rc_input_to_roll_pitch_rad
_TEN_DEG = math.radians(10.0)
# Clamps below are written `lo if x < lo else hi if x > hi else x`: the same value as
# min(max(x, lo), hi) (NaN and -0.0 included) without two builtin calls (the fast simulation
# decodes every RC override).


@dataclass(frozen=True)
class RcChannelMap:
    """One RC input channel as ArduPilot's RCx_* parameters describe it.

    channel: 1-based RC channel number (RCMAP_*).  min, trim, max: RCx_MIN/TRIM/MAX (us).
    reversed: RCx_REVERSED.  dead_zone: RCx_DZ (us; ArduCopter defaults 20 roll/pitch/yaw,
    30 throttle).
    """

    channel: int
    min: int = 1100
    trim: int = 1500
    max: int = 1900
    reversed: bool = False
    dead_zone: int = 20

    def __post_init__(self) -> None:
        if not 1 <= self.channel <= 18:
            raise ValueError(f"RC channel must be 1..18, got {self.channel}")
        if not self.min < self.trim < self.max:
            raise ValueError(f"need min < trim < max, got {self.min}, {self.trim}, {self.max}")
        if self.dead_zone < 0 or self.trim + self.dead_zone >= self.max:
            raise ValueError(f"dead zone {self.dead_zone} us does not fit the channel range")
        if self.trim - self.dead_zone <= self.min or self.min + self.dead_zone >= self.max:
            raise ValueError(f"dead zone {self.dead_zone} us does not fit the channel range")


@dataclass(frozen=True)
class ArduCopterParams:
    """The ArduCopter parameters the STABILIZE RC path depends on.

    roll, pitch, throttle, yaw: the channel maps (RCMAP_* and RCx_*).
    angle_max: ANGLE_MAX in rad (default 30 deg; must be 10..80 deg).
    hover_throttle: MOT_THST_HOVER (0.125..0.6875 keeps ArduCopter's expo unclamped).
    thrust_max: N, total thrust at motor throttle 1 with a full battery (MOT_THST_EXPO
    linearisation makes thrust proportional to throttle).
    pilot_yaw_rate: rad/s at full yaw stick (PILOT_Y_RATE; PILOT_Y_EXPO taken as 0).
    angle_boost: ATC_ANGLE_BOOST (ArduPilot default on): STABILIZE divides the pilot
    throttle by cos(tilt), so the stick sets the vertical thrust component.
    compensation: the motors' air-density gain on the throttle
    (AP_MotorsMulticopter::get_compensation_gain; 1 at sea level, 1/density ratio above).
    thrust_expo: MOT_THST_EXPO, the curve the firmware linearises.  true_thrust_expo: the
    propulsion's real curve (thrust = (1 - e) a + e a^2 of the actuator a), None = the same:
    thrust then is exactly proportional to the motor throttle.
    """

    roll: RcChannelMap
    pitch: RcChannelMap
    throttle: RcChannelMap
    yaw: RcChannelMap
    angle_max: float
    hover_throttle: float
    thrust_max: float
    pilot_yaw_rate: float
    angle_boost: bool = True
    compensation: float = 1.0
    thrust_expo: float = 0.65
    true_thrust_expo: float | None = None

    def __post_init__(self) -> None:
        if not math.radians(10.0) <= self.angle_max <= math.radians(80.0):
            raise ValueError(f"ANGLE_MAX must be 10..80 deg, got {math.degrees(self.angle_max)}")
        if not 0.0 < self.hover_throttle < 1.0:
            raise ValueError(f"MOT_THST_HOVER must be in (0, 1), got {self.hover_throttle}")
        if self.thrust_max <= 0.0:
            raise ValueError(f"thrust_max must be positive, got {self.thrust_max}")
        chans = [c.channel for c in (self.roll, self.pitch, self.throttle, self.yaw)]
        if len(set(chans)) != 4:
            raise ValueError(f"roll, pitch, throttle, yaw need distinct channels, got {chans}")


@dataclass(frozen=True)
class StabilizeTargets:
    """What STABILIZE asks of the attitude controller and motors for one set of sticks.

    roll, pitch: rad, ArduPilot NED body Euler angles (roll right positive, pitch nose-up
    positive).  throttle: motor throttle 0..1 after ArduCopter's hover expo
    (get_pilot_desired_throttle) and, if params.angle_boost, the angle boost at the target
    tilt (the steady state, once the attitude has reached its target).
    yaw_rate: rad/s, NED (positive clockwise seen from above).
    """

    roll: float
    pitch: float
    throttle: float
    yaw_rate: float


@dataclass(frozen=True)
class BatteryParams:
    """A linear battery model (thrust at fixed throttle falls as the pack drains).

    thrust_loss_per_minute: fraction of the full-battery thrust lost per minute of flight.
    voltage_full, voltage_empty: V.  capacity_minutes: flight time from full to empty.
    """

    thrust_loss_per_minute: float
    voltage_full: float
    voltage_empty: float
    capacity_minutes: float


def default_arducopter_params(
    thrust_max: float,
    hover_throttle: float,
    *,
    angle_max: float = math.radians(30.0),
    pilot_yaw_rate: float = math.radians(202.5),
    angle_boost: bool = True,
) -> ArduCopterParams:
    """ArduCopter defaults: RCMAP ch1 roll, ch2 pitch, ch3 throttle, ch4 yaw, RCx 1100/1500/1900,
    RCx_DZ 20 (throttle 30), ANGLE_MAX 30 deg, PILOT_Y_RATE 202.5 deg/s, ATC_ANGLE_BOOST on."""
    return ArduCopterParams(
        roll=RcChannelMap(1),
        pitch=RcChannelMap(2),
        throttle=RcChannelMap(3, dead_zone=30),
        yaw=RcChannelMap(4),
        angle_max=angle_max,
        hover_throttle=hover_throttle,
        thrust_max=thrust_max,
        pilot_yaw_rate=pilot_yaw_rate,
        angle_boost=angle_boost,
    )


def is_overridden(value: int, channel: int) -> bool:
    """Whether an RC_CHANNELS_OVERRIDE field carries a PWM (MAVLink semantics, as in
    ArduPilot's GCS_Common handle_rc_channels_override): channels 1-8 treat 0 (release) and
    65535 (ignore) as no value; channels 9-18 also 65534 (release)."""
    if value in (PWM_RELEASE, PWM_IGNORE):
        return False
    return not (channel > 8 and value == PWM_RELEASE_HIGH)


def norm_input_dz(pwm: int, ch: RcChannelMap) -> float:
    """Stick position -1..1 of an angle channel (RC_Channel::norm_input_dz).

    Zero within trim +- dead_zone; linear from the dead zone's edge to min / max; negated
    when reversed. The PWM is clamped to [min, max] first.
    """
    return stick_norm(int(pwm), ch.min, ch.trim, ch.max, ch.dead_zone, ch.reversed)


def stick_norm(r: int, lo_pwm: int, trim: int, hi_pwm: int, dead_zone: int, rev: bool) -> float:
    """`norm_input_dz` of PWM r on a channel given by its numbers (min, trim, max, dead
    zone, reversed): the kernels' form."""
    r = lo_pwm if r < lo_pwm else hi_pwm if r > hi_pwm else r
    lo, hi = trim - dead_zone, trim + dead_zone
    if r < lo:
        v = (r - lo) / (lo - lo_pwm)
    elif r > hi:
        v = (r - hi) / (hi_pwm - hi)
    else:
        v = 0.0
    v = -v if rev else v
    return -1.0 if v < -1.0 else 1.0 if v > 1.0 else v


def throttle_control_in(pwm: int, ch: RcChannelMap) -> int:
    """Throttle control_in 0..1000 (RC_Channel::pwm_to_range_dz, integer arithmetic).

    The clamped PWM is mirrored when reversed; zero up to min + dead_zone, then
    1000 (r - min - dz) / (max - min - dz) truncated (C integer division).
    """
    return throttle_in(int(pwm), ch.min, ch.max, ch.dead_zone, ch.reversed)


def throttle_in(r: int, lo_pwm: int, hi_pwm: int, dead_zone: int, rev: bool) -> int:
    """`throttle_control_in` of PWM r on a channel given by its numbers (the kernels' form)."""
    r = lo_pwm if r < lo_pwm else hi_pwm if r > hi_pwm else r
    if rev:
        r = hi_pwm - (r - lo_pwm)
    low = lo_pwm + dead_zone
    if r <= low:
        return 0
    return THROTTLE_RANGE * (r - low) // (hi_pwm - low)


def throttle_control_mid(ch: RcChannelMap) -> int:
    """control_in of mid-stick (RC_Channel::get_control_mid): 480 for 1100/1900, dz 30."""
    r_mid = (ch.min + ch.max) // 2
    low = ch.min + ch.dead_zone
    mid = THROTTLE_RANGE * (r_mid - low) // (ch.max - low)
    return mid if mid > 0 else THROTTLE_RANGE // 2


def hover_expo(hover_throttle: float) -> float:
    """The cubic's weight in get_pilot_desired_throttle: clamp(-(hover - 0.5)/0.375, -0.5, 1)."""
    e = -(hover_throttle - 0.5) / 0.375
    return -0.5 if e < -0.5 else 1.0 if e > 1.0 else e


def pilot_desired_throttle(control_in: int, params: ArduCopterParams) -> float:
    """Throttle 0..1 of a throttle control_in (Mode::get_pilot_desired_throttle).

    throttle_in is piecewise linear with 0.5 at mid-stick; out = (1 - e) in + e in^3 with
    e = hover_expo(MOT_THST_HOVER), so mid-stick gives exactly MOT_THST_HOVER (when the expo
    is not clamped).
    """
    return pilot_throttle(
        int(control_in), throttle_control_mid(params.throttle), params.hover_throttle
    )


def pilot_throttle(tc: int, mid: int, hover_throttle: float) -> float:
    """`pilot_desired_throttle` of control_in tc with mid-stick control_in `mid` (the
    kernels' form; ``x**3.0``, CPython's pow, which numba also calls)."""
    tc = 0 if tc < 0 else THROTTLE_RANGE if tc > THROTTLE_RANGE else tc
    x = tc * 0.5 / mid if tc < mid else 0.5 + (tc - mid) * 0.5 / (THROTTLE_RANGE - mid)
    e = hover_expo(hover_throttle)
    return x * (1.0 - e) + e * x**3.0


def lean_angles(roll_in: float, pitch_in: float, angle_max: float) -> tuple[float, float]:
    """(roll, pitch) rad, NED body, of normalised sticks (rc_input_to_roll_pitch_rad).

    tx = -tan(angle_max pitch_in), ty = tan(angle_max roll_in) (forward and right
    horizontal thrust per unit vertical thrust), limited in length to tan(angle_max)
    (STABILIZE's angle_limit = angle_max); pitch = -atan(tx), roll = atan(cos(pitch) ty).
    """
    a = ANGLE_MAX_CAP if angle_max > ANGLE_MAX_CAP else angle_max
    tx = -math.tan(a * pitch_in)
    ty = math.tan(a * roll_in)
    b = _TEN_DEG if angle_max < _TEN_DEG else angle_max
    limit = math.tan(a if b > a else b)
    norm = math.hypot(tx, ty)
    if norm > limit:
        tx, ty = tx * limit / norm, ty * limit / norm
    pitch = -math.atan(tx)
    roll = math.atan(math.cos(pitch) * ty)
    return roll, pitch


def angle_boost(throttle: float, roll: float, pitch: float) -> float:
    """Motor throttle of a pilot throttle at a tilt (AC_AttitudeControl_Multi::
    get_throttle_boosted): throttle * clamp(10 cos, 0, 1) / clamp(cos, 0.1, 1), with
    cos = cos(roll) cos(pitch) the cosine of the tilt; the motors then clamp to [0, 1]."""
    c = math.cos(roll) * math.cos(pitch)
    inverted = 10.0 * c
    inverted = 0.0 if inverted < 0.0 else 1.0 if inverted > 1.0 else inverted
    return throttle * inverted / (0.1 if c < 0.1 else 1.0 if c > 1.0 else c)


def stabilize_targets(channels: Sequence[int], params: ArduCopterParams) -> StabilizeTargets:
    """STABILIZE's attitude and throttle targets for one RC_CHANNELS_OVERRIDE (the compiled
    `stabilize_floats`).

    channels: the override's values (us), index 0 = channel 1 (usually 18 of them).
    A field that carries no PWM (0 / 65535, or 65534 on 9-18; or a channel beyond the
    sequence) means no input on that channel -- this simulator has no receiver to fall back
    to -- so roll, pitch and yaw sit at trim and throttle at its minimum (zero throttle).
    Other values are clamped to [min, max].
    """
    raw = [override_value(channels, ch) for ch in (params.roll, params.pitch, params.throttle)]
    roll, pitch, throttle, yaw_rate = compiled_stabilize()(
        *raw, override_value(channels, params.yaw), _stabilize_array(params)
    )
    return StabilizeTargets(roll=roll, pitch=pitch, throttle=throttle, yaw_rate=yaw_rate)


@functools.lru_cache(maxsize=64)
def _stabilize_array(params: ArduCopterParams) -> np.ndarray:
    return np.array(stabilize_constants(params))


def override_value(channels: Sequence[int], ch: RcChannelMap) -> int:
    """The override's raw field of `ch` (µs), 0 (no value) for a channel beyond it."""
    return int(channels[ch.channel - 1]) if ch.channel <= len(channels) else PWM_RELEASE


def stabilize_constants(params: ArduCopterParams) -> tuple[float, ...]:
    """`params` as the flat floats `stabilize_floats` reads: per channel (roll, pitch,
    throttle, yaw) its number, min, trim, max, dead zone and reversed (6 each), then
    ANGLE_MAX, MOT_THST_HOVER, the throttle's mid-stick control_in, angle boost (0/1),
    the compensation gain and the pilot yaw rate."""
    out: list[float] = []
    for ch in (params.roll, params.pitch, params.throttle, params.yaw):
        out += [ch.channel, ch.min, ch.trim, ch.max, ch.dead_zone, float(ch.reversed)]
    out += [params.angle_max, params.hover_throttle, throttle_control_mid(params.throttle)]
    out += [float(params.angle_boost), params.compensation, params.pilot_yaw_rate]
    return tuple(float(v) for v in out)


def _clamped_pwm(raw: int, c: Sequence[float] | np.ndarray, k: int) -> int:
    """The clamped PWM of a raw override field on the channel at c[k:k+6], -1 for none."""
    if not is_overridden(raw, int(c[k])):
        return -1
    lo, hi = int(c[k + 1]), int(c[k + 3])
    return lo if raw < lo else hi if raw > hi else raw


def _stick(raw: int, c: Sequence[float] | np.ndarray, k: int) -> float:
    r = _clamped_pwm(raw, c, k)
    if r < 0:
        return 0.0
    return stick_norm(r, int(c[k + 1]), int(c[k + 2]), int(c[k + 3]), int(c[k + 4]), c[k + 5] != 0)


def stabilize_floats(
    roll_raw: int, pitch_raw: int, throttle_raw: int, yaw_raw: int, c: Sequence[float] | np.ndarray
) -> tuple[float, float, float, float]:
    """STABILIZE's targets (`stabilize_targets`) of the four channels' raw override fields
    (`override_value`) and `stabilize_constants` c: (roll, pitch, throttle, yaw_rate)."""
    roll_in = _stick(roll_raw, c, 0)
    pitch_in = _stick(pitch_raw, c, 6)
    yaw_in = _stick(yaw_raw, c, 18)
    r = _clamped_pwm(throttle_raw, c, 12)
    control = 0 if r < 0 else throttle_in(r, int(c[13]), int(c[15]), int(c[16]), c[17] != 0)

    roll, pitch = lean_angles(roll_in, pitch_in, c[24])
    throttle = pilot_throttle(control, int(c[26]), c[25])
    if c[27] != 0.0:
        throttle = angle_boost(throttle, roll, pitch)
    if c[28] != 1.0:
        throttle *= c[28]  # AP_MotorsMatrix::output_armed_stabilizing
    throttle = 0.0 if throttle < 0.0 else 1.0 if throttle > 1.0 else throttle
    return roll, pitch, throttle, c[29] * yaw_in


@functools.cache
def compiled_stabilize() -> Callable[..., tuple[float, float, float, float]]:
    """`stabilize_floats` compiled (sitl.kernels), for the simulators and `stabilize_targets`."""
    overridden = compiled(is_overridden)
    clamped = compiled(_clamped_pwm, is_overridden=overridden)
    return compiled(
        stabilize_floats,
        _stick=compiled(_stick, _clamped_pwm=clamped, stick_norm=compiled(stick_norm)),
        _clamped_pwm=clamped,
        throttle_in=compiled(throttle_in),
        lean_angles=compiled(lean_angles),
        pilot_throttle=compiled(pilot_throttle, hover_expo=compiled(hover_expo)),
        angle_boost=compiled(angle_boost),
    )


def thrust_direction(roll: float, pitch: float, heading: float) -> np.ndarray:
    """Unit thrust vector in the world frame (z up) of NED body Euler roll and pitch, as an
    array (`thrust_direction_floats`)."""
    return np.array(thrust_direction_floats(roll, pitch, heading))


def thrust_direction_floats(
    roll: float, pitch: float, heading: float
) -> tuple[float, float, float]:
    """Unit thrust vector in the world frame (z up) of NED body Euler roll and pitch.

    heading: the vehicle's yaw in the world (rad, about +z from +x).  In the heading frame
    (forward f = (cos h, sin h, 0), right r = (sin h, -cos h, 0), up e3) the body's -z
    axis of R = Rz Ry(pitch) Rx(roll) is (-sin(pitch) cos(roll), sin(roll),
    cos(pitch) cos(roll)): nose down (pitch < 0) tilts it forward, roll right toward r.
    """
    ch, sh = math.cos(heading), math.sin(heading)
    cr, sr = math.cos(roll), math.sin(roll)
    a = -math.sin(pitch) * cr
    return (a * ch + sr * sh, a * sh - sr * ch, math.cos(pitch) * cr)


def thrust_factor(t: float, battery: BatteryParams) -> float:
    """Thrust at fixed throttle relative to a full battery after t s of flight:
    1 - thrust_loss_per_minute * t / 60, never below 0."""
    return thrust_fraction(t, battery.thrust_loss_per_minute)


def thrust_fraction(t: float, loss_per_minute: float) -> float:
    """`thrust_factor` with the battery given by its thrust loss per minute."""
    f = 1.0 - loss_per_minute * (0.0 if t < 0.0 else t) / 60.0
    return 0.0 if f < 0.0 else f


def battery_voltage(t: float, battery: BatteryParams) -> float:
    """Pack voltage after t s: linear from voltage_full to voltage_empty over
    capacity_minutes, and on at that rate after it (a pack drained past empty sags on, as its
    thrust keeps falling: nothing holds it at voltage_empty), never below 0."""
    frac = max(t, 0.0) / (60.0 * battery.capacity_minutes)
    volts = battery.voltage_full + (battery.voltage_empty - battery.voltage_full) * frac
    return max(volts, 0.0)


def delivered_thrust(
    throttle: float, t: float, params: ArduCopterParams, battery: BatteryParams
) -> float:
    """Total thrust (N) of a motor throttle at time t: throttle * thrust_max * thrust_factor(t)
    (with a true_thrust_expo, the propulsion's curve of the linearised actuator instead of
    the throttle); the compiled `thrust_floats`."""
    return float(compiled_thrust()(float(throttle), float(t), *thrust_constants(params, battery)))


def thrust_constants(params: ArduCopterParams, battery: BatteryParams) -> tuple[float, ...]:
    """The arguments of `thrust_floats` after the time: (thrust_max, the thrust loss per
    minute, e = MOT_THST_EXPO clamped to [-1, 1], (1 - e)^2, true_thrust_expo (NaN: None))."""
    e = _clamp_expo(params.thrust_expo)
    true = math.nan if params.true_thrust_expo is None else float(params.true_thrust_expo)
    return (params.thrust_max, battery.thrust_loss_per_minute, e, (1.0 - e) ** 2, true)


def thrust_floats(
    throttle: float,
    t: float,
    thrust_max: float,
    loss_per_minute: float,
    e: float,
    e1sq: float,
    true_expo: float,
) -> float:
    """`delivered_thrust` with the vehicle and battery given by `thrust_constants` (the
    kernels' form; true_expo NaN: none)."""
    throttle = 0.0 if throttle < 0.0 else 1.0 if throttle > 1.0 else throttle
    if true_expo == true_expo:
        throttle = actuator_thrust(actuator_root(throttle, e, e1sq), true_expo)
    return throttle * thrust_max * thrust_fraction(t, loss_per_minute)


@functools.cache
def compiled_thrust() -> Callable[..., float]:
    """`thrust_floats` compiled (sitl.kernels), for the simulators and `delivered_thrust`."""
    return compiled(
        thrust_floats,
        actuator_thrust=compiled(actuator_thrust),
        actuator_root=compiled(actuator_root),
        thrust_fraction=compiled(thrust_fraction),
    )


def _clamp_expo(expo: float) -> float:
    return -1.0 if expo < -1.0 else 1.0 if expo > 1.0 else expo


def thrust_actuator(thrust: float, expo: float) -> float:
    """The actuator fraction (0..1 of MOT_SPIN_MIN..MAX) the firmware outputs for a thrust
    fraction (AP_Motors_Thrust_Linearization::apply_thrust_curve_and_volt_scaling, no
    battery scaling): the root of (1 - e) a + e a^2 = thrust, e = clamp(expo, -1, 1)."""
    e = _clamp_expo(expo)
    return actuator_root(thrust, e, (1.0 - e) ** 2)


def actuator_root(thrust: float, e: float, e1sq: float) -> float:
    """`thrust_actuator` with e clamped and e1sq = (1 - e) ** 2 given (CPython's pow: a
    kernel computing it would multiply instead, which differs in the last bit)."""
    if e == 0.0:
        return thrust
    a = ((e - 1.0) + math.sqrt(max(e1sq + 4.0 * e * thrust, 0.0))) / (2.0 * e)
    return 0.0 if a < 0.0 else 1.0 if a > 1.0 else a


def actuator_thrust(actuator: float, expo: float) -> float:
    """Thrust fraction of an actuator fraction on a propulsion whose curve has `expo`:
    (1 - e) a + e a^2 (the model MOT_THST_EXPO describes)."""
    return (1.0 - expo) * actuator + expo * actuator * actuator


def steady_state_force(
    channels: Sequence[int],
    heading: float,
    t: float,
    params: ArduCopterParams,
    battery: BatteryParams,
) -> np.ndarray:
    """(3,) N, world frame: the thrust an override produces once the attitude has reached
    its targets (stabilize_targets, thrust_direction, delivered_thrust composed)."""
    tg = stabilize_targets(channels, params)
    return delivered_thrust(tg.throttle, t, params, battery) * thrust_direction(
        tg.roll, tg.pitch, heading
    )
