"""sitl/model/arducopter.py: ArduCopter STABILIZE RC handling, checked against numbers worked out by
hand from ArduPilot's RC_Channel.cpp, mode.cpp, control.cpp and AC_AttitudeControl_Multi.cpp
(see docs/actuation.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    RcChannelMap,
    angle_boost,
    battery_voltage,
    default_arducopter_params,
    delivered_thrust,
    is_overridden,
    norm_input_dz,
    stabilize_targets,
    throttle_control_in,
    throttle_control_mid,
    thrust_direction,
    thrust_factor,
)

THETA = math.radians(30.0)
P = default_arducopter_params(thrust_max=20.0, hover_throttle=0.35)
P_NOBOOST = default_arducopter_params(thrust_max=20.0, hover_throttle=0.35, angle_boost=False)


def rc(roll: int = 1500, pitch: int = 1500, thr: int = 1500, yaw: int = 1500) -> list[int]:
    """An 18-channel override with the default RCMAP."""
    return [roll, pitch, thr, yaw] + [65535] * 4 + [0] * 10


# --- roll / pitch ---------------------------------------------------------------------------


def test_trim_and_dead_zone_give_level() -> None:
    for pwm in (1500, 1480, 1520, 1490, 1510):
        tg = stabilize_targets(rc(roll=pwm, pitch=pwm), P)
        assert tg.roll == 0.0 and tg.pitch == 0.0
    # One us past the dead zone: 1/380 of full stick -> pitch = ANGLE_MAX / 380 exactly.
    tg = stabilize_targets(rc(pitch=1521), P)
    assert tg.pitch == pytest.approx(THETA / 380, rel=1e-12)
    tg = stabilize_targets(rc(pitch=1479), P)
    assert tg.pitch == pytest.approx(-THETA / 380, rel=1e-12)


def test_full_stick_gives_angle_max() -> None:
    assert stabilize_targets(rc(roll=1900), P).roll == pytest.approx(THETA, abs=1e-12)
    assert stabilize_targets(rc(roll=1100), P).roll == pytest.approx(-THETA, abs=1e-12)
    assert stabilize_targets(rc(pitch=1900), P).pitch == pytest.approx(THETA, abs=1e-12)
    assert stabilize_targets(rc(pitch=1100), P).pitch == pytest.approx(-THETA, abs=1e-12)
    # Beyond [min, max] is clamped.
    assert stabilize_targets(rc(roll=2100), P).roll == pytest.approx(THETA, abs=1e-12)
    assert stabilize_targets(rc(pitch=900), P).pitch == pytest.approx(-THETA, abs=1e-12)


def test_half_stick_pitch_is_linear_in_angle() -> None:
    # pitch = -atan(-tan(a * pitch_in)) = a * pitch_in when unlimited: 1710 -> 190/380 = 0.5.
    assert stabilize_targets(rc(pitch=1710), P).pitch == pytest.approx(THETA / 2, abs=1e-12)
    # roll with pitch = 0: atan(tan(a * 0.5)) = 15 deg.
    assert stabilize_targets(rc(roll=1710), P).roll == pytest.approx(THETA / 2, abs=1e-12)


def test_diagonal_full_stick_is_circularly_limited() -> None:
    """Full roll and pitch: |(tx, ty)| = sqrt(2) tan 30 is cut to tan 30, so the total tilt
    is ANGLE_MAX, not more; pitch = -atan(tan30/sqrt2) = -22.21 deg, roll = 20.70 deg."""
    tg = stabilize_targets(rc(roll=1900, pitch=1100), P)
    d = thrust_direction(tg.roll, tg.pitch, 0.0)
    assert math.acos(d[2]) == pytest.approx(THETA, abs=1e-12)
    assert tg.pitch == pytest.approx(-math.atan(math.tan(THETA) / math.sqrt(2)), abs=1e-12)
    assert math.degrees(tg.pitch) == pytest.approx(-22.208, abs=1e-3)
    assert math.degrees(tg.roll) == pytest.approx(20.705, abs=1e-3)
    # azimuth 45 deg between forward (+x) and right (-y)
    assert d[0] == pytest.approx(-d[1], abs=1e-12)


def test_reversed_channels_mirror() -> None:
    rev = RcChannelMap(1, reversed=True)
    for pwm in (1100, 1300, 1479, 1500, 1521, 1750, 1900):
        assert norm_input_dz(pwm, rev) == -norm_input_dz(pwm, RcChannelMap(1))
    thr = RcChannelMap(3, dead_zone=30)
    thr_rev = RcChannelMap(3, dead_zone=30, reversed=True)
    for pwm in (1100, 1130, 1200, 1500, 1777, 1900):
        assert throttle_control_in(pwm, thr_rev) == throttle_control_in(3000 - pwm, thr)


def test_asymmetric_trim_scales_each_side() -> None:
    ch = RcChannelMap(1, min=1000, trim=1520, max=2000, dead_zone=20)
    assert norm_input_dz(1000, ch) == -1.0
    assert norm_input_dz(2000, ch) == 1.0
    assert norm_input_dz(1250, ch) == pytest.approx((1250 - 1500) / 500)
    assert norm_input_dz(1770, ch) == pytest.approx((1770 - 1540) / 460)


# --- throttle -------------------------------------------------------------------------------


def test_throttle_mid_stick_is_hover() -> None:
    # get_control_mid: 1000 * (1500 - 1130) // 770 = 480.
    assert throttle_control_mid(P.throttle) == 480
    for hover in (0.2, 0.35, 0.5, 0.6):
        p = default_arducopter_params(20.0, hover)
        assert stabilize_targets(rc(thr=1500), p).throttle == pytest.approx(hover, abs=1e-15)


def test_throttle_curve_values() -> None:
    # Throttle dead zone: up to min + 30 gives zero.
    for pwm in (1100, 1115, 1130):
        assert stabilize_targets(rc(thr=pwm), P).throttle == 0.0
    assert stabilize_targets(rc(thr=1900), P).throttle == pytest.approx(1.0, abs=1e-15)
    # 1700: control_in = 570000 // 770 = 740; x = 0.5 + 260 * 0.5 / 520 = 0.75;
    # expo = 0.15 / 0.375 = 0.4; out = 0.6 * 0.75 + 0.4 * 0.75^3 = 0.61875.
    assert throttle_control_in(1700, P.throttle) == 740
    assert stabilize_targets(rc(thr=1700), P).throttle == pytest.approx(0.61875, abs=1e-15)
    # 1300: control_in = 170000 // 770 = 220; x = 220 * 0.5 / 480; out = 0.6 x + 0.4 x^3.
    x = 220 * 0.5 / 480
    assert stabilize_targets(rc(thr=1300), P).throttle == pytest.approx(0.6 * x + 0.4 * x**3)


def test_angle_boost_keeps_vertical_thrust() -> None:
    """ATC_ANGLE_BOOST: at full pitch (30 deg) the motor throttle is hover / cos 30, so the
    vertical thrust equals the level hover thrust; without the boost it is hover."""
    tg = stabilize_targets(rc(pitch=1100), P)
    assert tg.throttle == pytest.approx(0.35 / math.cos(THETA), abs=1e-15)
    d = thrust_direction(tg.roll, tg.pitch, 0.0)
    assert tg.throttle * d[2] == pytest.approx(0.35, abs=1e-15)
    assert stabilize_targets(rc(pitch=1100), P_NOBOOST).throttle == pytest.approx(0.35)
    # Near-inverted fade-out and the 0.1 clamp of get_throttle_boosted.
    assert angle_boost(0.5, math.radians(89.0), 0.0) == pytest.approx(
        0.5 * 10 * math.cos(math.radians(89.0)) / 0.1
    )
    # Motor throttle saturates at 1.
    assert stabilize_targets(rc(thr=1900, roll=1900), P).throttle == 1.0


# --- yaw and no-override values -------------------------------------------------------------


def test_yaw_rate() -> None:
    assert stabilize_targets(rc(yaw=1900), P).yaw_rate == pytest.approx(math.radians(202.5))
    assert stabilize_targets(rc(yaw=1100), P).yaw_rate == pytest.approx(-math.radians(202.5))
    assert stabilize_targets(rc(yaw=1515), P).yaw_rate == 0.0


@pytest.mark.parametrize("value", [0, 65535])
def test_not_overridden_channels(value: int) -> None:
    """0 / 65535: no input -> sticks at trim, throttle at min (zero throttle)."""
    tg = stabilize_targets([value] * 18, P)
    assert (tg.roll, tg.pitch, tg.throttle, tg.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    # Only the throttle missing: still level-stick handling of the others.
    tg = stabilize_targets(rc(roll=1900, thr=value), P)
    assert tg.throttle == 0.0 and tg.roll == pytest.approx(THETA)
    # A short sequence: missing channels count as not overridden.
    assert stabilize_targets([1900, 1500], P).throttle == 0.0


def test_override_semantics_by_channel() -> None:
    # MAVLink RC_CHANNELS_OVERRIDE: 65534 is a PWM on 1-8 (clamped), "release" on 9-18.
    assert is_overridden(65534, 1) and not is_overridden(65534, 9)
    assert not is_overridden(0, 3) and not is_overridden(65535, 12) and is_overridden(1500, 12)
    assert stabilize_targets(rc(roll=65534), P).roll == pytest.approx(THETA)
    # RCMAP throttle on channel 9: 65534 there means no throttle.
    p9 = ArduCopterParams(
        roll=RcChannelMap(1),
        pitch=RcChannelMap(2),
        throttle=RcChannelMap(9, dead_zone=30),
        yaw=RcChannelMap(4),
        angle_max=THETA,
        hover_throttle=0.35,
        thrust_max=20.0,
        pilot_yaw_rate=1.0,
    )
    ch = rc()
    ch[8] = 65534
    assert stabilize_targets(ch, p9).throttle == 0.0
    ch[8] = 1500
    assert stabilize_targets(ch, p9).throttle == pytest.approx(0.35)


# --- thrust direction -----------------------------------------------------------------------


def test_thrust_direction_signs() -> None:
    """Heading 0 (facing +x): pitch stick forward (low PWM) -> +x; roll right (high PWM) ->
    -y. Heading 90 deg (facing +y): the same sticks -> +y and +x."""
    fwd = stabilize_targets(rc(pitch=1300), P)
    right = stabilize_targets(rc(roll=1700), P)
    assert fwd.pitch < 0.0 and right.roll > 0.0
    d = thrust_direction(fwd.roll, fwd.pitch, 0.0)
    assert d[0] == pytest.approx(math.sin(-fwd.pitch)) and d[1] == pytest.approx(0.0, abs=1e-15)
    d = thrust_direction(right.roll, right.pitch, 0.0)
    assert d[1] == pytest.approx(-math.sin(right.roll)) and d[0] == pytest.approx(0, abs=1e-15)
    h = math.pi / 2
    d = thrust_direction(fwd.roll, fwd.pitch, h)
    assert d[1] == pytest.approx(math.sin(-fwd.pitch)) and d[0] == pytest.approx(0, abs=1e-15)
    d = thrust_direction(right.roll, right.pitch, h)
    assert d[0] == pytest.approx(math.sin(right.roll)) and d[1] == pytest.approx(0, abs=1e-15)


def test_thrust_direction_matches_rotation_matrix() -> None:
    """Against the NED rotation Rz(yaw) Ry(pitch) Rx(roll) of the body -z axis, mapped to
    the z-up world (x_w = x_n, y_w = -y_n, z_w = -z_n with heading = -yaw_ned)."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        r, p, h = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-np.pi, np.pi)
        y = -h
        rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
        ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
        rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
        t_ned = rz @ ry @ rx @ np.array([0.0, 0.0, -1.0])
        t_world = np.array([t_ned[0], -t_ned[1], -t_ned[2]])
        np.testing.assert_allclose(thrust_direction(r, p, h), t_world, atol=1e-14)


# --- battery --------------------------------------------------------------------------------

BAT = BatteryParams(
    thrust_loss_per_minute=0.02, voltage_full=16.8, voltage_empty=14.0, capacity_minutes=10.0
)


def test_battery_thrust_factor_is_linear() -> None:
    ts = np.array([0.0, 60.0, 120.0, 300.0, 450.0])
    tf = np.array([thrust_factor(t, BAT) for t in ts])
    np.testing.assert_allclose(tf, [1.0, 0.98, 0.96, 0.90, 0.85], atol=1e-15)
    assert thrust_factor(1e6, BAT) == 0.0
    assert battery_voltage(0.0, BAT) == 16.8
    assert battery_voltage(300.0, BAT) == pytest.approx(15.4)
    assert battery_voltage(600.0, BAT) == pytest.approx(14.0)
    assert battery_voltage(900.0, BAT) == pytest.approx(12.6)  # past empty: sagging on
    assert battery_voltage(1e6, BAT) == 0.0


def test_delivered_thrust_falls_with_battery() -> None:
    assert delivered_thrust(0.35, 0.0, P, BAT) == pytest.approx(7.0)
    assert delivered_thrust(0.35, 300.0, P, BAT) == pytest.approx(7.0 * 0.90)
    assert delivered_thrust(1.5, 0.0, P, BAT) == pytest.approx(20.0)
    assert delivered_thrust(-0.1, 0.0, P, BAT) == 0.0


def test_params_validation() -> None:
    with pytest.raises(ValueError):
        RcChannelMap(1, min=1500, trim=1500)
    with pytest.raises(ValueError):
        default_arducopter_params(20.0, 0.35, angle_max=math.radians(85.0))
    with pytest.raises(ValueError):
        ArduCopterParams(
            roll=RcChannelMap(1),
            pitch=RcChannelMap(1),
            throttle=RcChannelMap(3),
            yaw=RcChannelMap(4),
            angle_max=THETA,
            hover_throttle=0.35,
            thrust_max=20.0,
            pilot_yaw_rate=1.0,
        )


# --- the float cores and their compiled kernel ------------------------------------------------
def _variants() -> list[ArduCopterParams]:
    """Default sticks, and maps with reversed channels, odd dead zones and channel numbers, a
    large ANGLE_MAX (the lean limit binds), no boost, a density gain."""
    from dataclasses import replace

    odd = replace(
        P,
        roll=RcChannelMap(7, 1000, 1480, 2000, reversed=True, dead_zone=35),
        pitch=RcChannelMap(2, 1050, 1500, 1950, dead_zone=0),
        throttle=RcChannelMap(12, 990, 1500, 2010, reversed=True, dead_zone=45),
        yaw=RcChannelMap(4, 1100, 1520, 1900, reversed=True),
        angle_max=math.radians(70.0),
        compensation=1.13,
    )
    return [P, P_NOBOOST, odd, replace(P, hover_throttle=0.6, angle_max=math.radians(12.0))]


def _overrides(params: ArduCopterParams, rng: np.random.Generator) -> list[list[int]]:
    """Random and swept sticks, with the no-value fields (0, 65535, 65534) and short ones."""
    chans = [params.roll.channel, params.pitch.channel, params.throttle.channel]
    chans.append(params.yaw.channel)
    out = []
    for _ in range(3000):
        v = [int(a) for a in rng.integers(800, 2200, 18)]
        for c in chans:
            if rng.random() < 0.08:
                v[c - 1] = int(rng.choice([0, 65535, 65534]))
        out.append(v)
    for c in chans:  # every PWM of one channel, the others at their trim
        for pwm in range(850, 2150):
            v = [1500] * 18
            v[c - 1] = pwm
            out.append(v)
    out += [[], [1500] * 3, [1600] * 12]
    return out


def test_stabilize_kernel_equals_its_uncompiled_self():
    """`stabilize_targets` (the compiled `stabilize_floats`) against the same code run as
    Python: the same IEEE operations and libm's tan / atan / cos / hypot, which numba and
    CPython both call (asserted to 1e-12 relative: a library's last bit, not a formula)."""
    from sitl.kernels import uncompiled
    from sitl.model.arducopter import compiled_stabilize, override_value, stabilize_constants

    plain = uncompiled(compiled_stabilize())
    rng = np.random.default_rng(4)
    for params in _variants():
        c = np.array(stabilize_constants(params))
        for ch in _overrides(params, rng):
            tg = stabilize_targets(ch, params)
            raw = [override_value(ch, m) for m in (params.roll, params.pitch)]
            raw += [override_value(ch, m) for m in (params.throttle, params.yaw)]
            want = plain(*raw, c)
            got = (tg.roll, tg.pitch, tg.throttle, tg.yaw_rate)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15, err_msg=str(ch))


def test_thrust_kernel_equals_its_uncompiled_self():
    """With and without a true thrust curve: `delivered_thrust` (the compiled `thrust_floats`)
    against the same code run as Python (only +, *, / and sqrt: equal to 1e-12 relative)."""
    from dataclasses import replace

    from sitl.kernels import uncompiled
    from sitl.model.arducopter import compiled_thrust, thrust_constants

    plain = uncompiled(compiled_thrust())
    battery = BatteryParams(0.03, 12.6, 10.5, 15.0)
    rng = np.random.default_rng(5)
    for vp in (
        P,
        replace(P, true_thrust_expo=0.4),
        replace(P, thrust_expo=0.55, true_thrust_expo=0.8),
    ):
        c = thrust_constants(vp, battery)
        for throttle, t in zip(
            rng.uniform(-0.1, 1.1, 5000), rng.uniform(-5, 3000, 5000), strict=True
        ):
            got = delivered_thrust(float(throttle), float(t), vp, battery)
            assert got == pytest.approx(plain(float(throttle), float(t), *c), rel=1e-12, abs=1e-15)
