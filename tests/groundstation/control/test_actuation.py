"""groundstation/control/actuation.py: force -> PWM is the inverse of
sitl/model/arducopter.py up to the 1 us PWM quantisation (bounds derived in
docs/actuation.md, "Quantisation")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from groundstation.control.actuation import (
    Actuation,
    force_to_channels,
    release_channels,
    stick_to_pwm,
    throttle_to_pwm,
)
from groundstation.signals import RcCommand
from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    RcChannelMap,
    default_arducopter_params,
    delivered_thrust,
    hover_expo,
    norm_input_dz,
    stabilize_targets,
    steady_state_force,
    throttle_control_mid,
    thrust_direction,
    thrust_factor,
)

FULL = BatteryParams(0.0, 16.8, 14.0, 10.0)
BAT = BatteryParams(0.02, 16.8, 14.0, 10.0)

DEFAULT = default_arducopter_params(thrust_max=20.0, hover_throttle=0.35)
NOBOOST = default_arducopter_params(thrust_max=20.0, hover_throttle=0.35, angle_boost=False)
CUSTOM = ArduCopterParams(
    roll=RcChannelMap(2, min=1000, trim=1520, max=2000, dead_zone=10),
    pitch=RcChannelMap(1, reversed=True),
    throttle=RcChannelMap(3, min=1000, trim=1500, max=2000, dead_zone=40, reversed=True),
    yaw=RcChannelMap(4, trim=1510),
    angle_max=math.radians(45.0),
    hover_throttle=0.5,
    thrust_max=35.0,
    pilot_yaw_rate=math.radians(90.0),
)
HEAVY_HOVER = default_arducopter_params(thrust_max=15.0, hover_throttle=0.6)
ALL = [DEFAULT, NOBOOST, CUSTOM, HEAVY_HOVER]


def angle_step(ch: RcChannelMap) -> float:
    """Largest stick change per us on either side of the dead zone."""
    return 1.0 / min(ch.max - ch.trim - ch.dead_zone, ch.trim - ch.dead_zone - ch.min)


def direction_bound(p: ArduCopterParams) -> float:
    """First-order bound on the thrust-direction error (rad) from rounding both sticks to
    the nearest us: |d(d)| <= a sec(a) |dv|, |dv| <= sqrt(dv_r^2 + dv_p^2), dv <= step / 2.
    (docs/actuation.md derives it.) 1% margin for the second-order term."""
    a = p.angle_max
    dv = 0.5 * math.hypot(angle_step(p.roll), angle_step(p.pitch))
    return 1.01 * a / math.cos(a) * dv


def pilot_throttle_bound(p: ArduCopterParams) -> float:
    """Half the largest gap between neighbouring achievable pilot throttles: control_in
    moves by at most ceil(1000 / (max - min - dz)) per us, throttle_in by 0.5 / min(mid,
    1000 - mid) per control unit, the expo's slope is at most (1 - e) + 3 max(e, 0)."""
    ch = p.throttle
    units = math.ceil(1000 / (ch.max - ch.min - ch.dead_zone))
    mid = throttle_control_mid(ch)
    e = hover_expo(p.hover_throttle)
    slope = (1 - e) + 3 * max(e, 0.0)
    return 0.5 * units * slope * 0.5 / min(mid, 1000 - mid)


def random_forces(p: ArduCopterParams, rng: np.random.Generator, n: int):
    """Forces inside the envelope: tilt < 0.97 ANGLE_MAX, motor throttle 0.25..0.95."""
    for _ in range(n):
        tilt = rng.uniform(0.0, 0.97 * p.angle_max)
        az = rng.uniform(-np.pi, np.pi)
        mag = rng.uniform(0.25, 0.95) * p.thrust_max
        d = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        yield mag * d, rng.uniform(-np.pi, np.pi)


@pytest.mark.parametrize("p", ALL, ids=["default", "noboost", "custom", "heavy"])
def test_round_trip_within_quantisation(p: ArduCopterParams) -> None:
    rng = np.random.default_rng(42)
    bound_dir = direction_bound(p)
    worst_dir = worst_rel = 0.0
    for u, h in random_forces(p, rng, 400):
        ch = force_to_channels(u, h, p)
        assert all(isinstance(c, int) for c in ch) and len(ch) == 18
        f = steady_state_force(ch, h, 0.0, p, FULL)
        ang = math.acos(min(1.0, float(f @ u) / (np.linalg.norm(f) * np.linalg.norm(u))))
        rel = abs(np.linalg.norm(f) / np.linalg.norm(u) - 1.0)
        worst_dir, worst_rel = max(worst_dir, ang), max(worst_rel, rel)
        assert ang <= bound_dir
        # magnitude: pilot throttle error <= bound; motor = pilot / cos(tilt) (with boost)
        tg = stabilize_targets(ch, p)
        cos_tilt = math.cos(tg.roll) * math.cos(tg.pitch) if p.angle_boost else 1.0
        motor_wanted = np.linalg.norm(u) / p.thrust_max
        assert abs(tg.throttle - motor_wanted) <= pilot_throttle_bound(p) / cos_tilt + 1e-12
        assert rel < 0.01
    # default map, 30 deg: bound 0.5236 * 1.1547 * 0.7071 / 380 * 1.01 = 1.136e-3 rad
    if p is DEFAULT:
        assert bound_dir == pytest.approx(1.136e-3, abs=1e-6)
        assert worst_dir > 0.3 * bound_dir  # the bound is not vacuous
    assert worst_rel > 0.0


@pytest.mark.parametrize("p", ALL, ids=["default", "noboost", "custom", "heavy"])
def test_inverse_reproduces_exact_channels(p: ArduCopterParams) -> None:
    """A force that some PWM set produces exactly maps back to that PWM set."""
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 200:

        def pick(ch: RcChannelMap) -> int:
            lo, hi = ch.trim - ch.dead_zone, ch.trim + ch.dead_zone
            r = int(rng.integers(ch.min, ch.max + 1))
            return r if (r < lo or r > hi) else ch.trim

        roll, pitch = pick(p.roll), pick(p.pitch)
        tmin, tmax = p.throttle.min, p.throttle.max
        thr = int(rng.integers(tmin + (tmax - tmin) // 4, tmax - (tmax - tmin) // 10))
        if p.throttle.reversed:
            thr = tmin + tmax - thr
        ch = [65535] * 8 + [0] * 10
        ch[p.roll.channel - 1], ch[p.pitch.channel - 1] = roll, pitch
        ch[p.throttle.channel - 1], ch[p.yaw.channel - 1] = thr, p.yaw.trim
        rv, pv = norm_input_dz(roll, p.roll), norm_input_dz(pitch, p.pitch)
        if math.hypot(math.tan(p.angle_max * rv), math.tan(p.angle_max * pv)) >= math.tan(
            p.angle_max
        ):
            continue  # circular limit active: many sticks give the same tilt
        if stabilize_targets(ch, p).throttle >= 1.0:
            continue  # motor saturated
        h = float(rng.uniform(-np.pi, np.pi))
        u = steady_state_force(ch, h, 0.0, p, FULL)
        assert force_to_channels(u, h, p) == tuple(ch)
        checked += 1


def test_battery_estimate_is_divided_out() -> None:
    u = np.array([1.0, -2.0, 9.0])
    t = 300.0  # 10 % thrust lost
    k = thrust_factor(t, BAT)
    assert k == pytest.approx(0.9)
    ch = force_to_channels(u, 0.4, DEFAULT, thrust_factor_estimate=k)
    f = steady_state_force(ch, 0.4, t, DEFAULT, BAT)
    assert np.linalg.norm(f) == pytest.approx(np.linalg.norm(u), rel=0.01)
    # Without the estimate the vehicle delivers 90 %: what (43)'s integral must absorb.
    f1 = steady_state_force(force_to_channels(u, 0.4, DEFAULT), 0.4, t, DEFAULT, BAT)
    assert np.linalg.norm(f1) / np.linalg.norm(u) == pytest.approx(0.9, rel=0.01)


def test_hover_force_is_mid_stick() -> None:
    """Weight = MOT_THST_HOVER * thrust_max straight up -> every stick at trim."""
    ch = force_to_channels(np.array([0.0, 0.0, 7.0]), 1.234, DEFAULT)
    assert ch[:4] == (1500, 1500, 1500, 1500)


def test_signs_at_heading_0_and_90() -> None:
    """Heading 0: +x force -> pitch forward (low PWM); -y force -> roll right (high PWM).
    Heading 90 deg: +y -> pitch forward, +x -> roll right."""
    up = np.array([0.0, 0.0, 7.0])
    ch = force_to_channels(up + np.array([2.0, 0.0, 0.0]), 0.0, DEFAULT)
    assert ch[1] < 1480 and 1480 <= ch[0] <= 1520
    ch = force_to_channels(up + np.array([0.0, -2.0, 0.0]), 0.0, DEFAULT)
    assert ch[0] > 1520 and 1480 <= ch[1] <= 1520
    ch = force_to_channels(up + np.array([0.0, 2.0, 0.0]), math.pi / 2, DEFAULT)
    assert ch[1] < 1480 and 1480 <= ch[0] <= 1520
    ch = force_to_channels(up + np.array([2.0, 0.0, 0.0]), math.pi / 2, DEFAULT)
    assert ch[0] > 1520 and 1480 <= ch[1] <= 1520


def test_tilt_saturation_keeps_azimuth_and_vertical() -> None:
    u = np.array([10.0, 5.0, 5.0])  # 65.9 deg from vertical
    h = 0.7
    ch = force_to_channels(u, h, DEFAULT)
    tg = stabilize_targets(ch, DEFAULT)
    d = thrust_direction(tg.roll, tg.pitch, h)
    assert math.acos(d[2]) == pytest.approx(math.radians(30.0), abs=direction_bound(DEFAULT))
    assert math.atan2(d[1], d[0]) == pytest.approx(math.atan2(5.0, 10.0), abs=2e-3)
    f = steady_state_force(ch, h, 0.0, DEFAULT, FULL)
    assert f[2] == pytest.approx(5.0, rel=0.01)


def test_thrust_saturation_keeps_direction() -> None:
    u = np.array([3.0, 0.0, 30.0])  # 30.15 N > thrust_max 20 N
    ch = force_to_channels(u, 0.0, DEFAULT)
    tg = stabilize_targets(ch, DEFAULT)
    assert tg.throttle == pytest.approx(1.0, abs=2.5e-3)
    d = thrust_direction(tg.roll, tg.pitch, 0.0)
    assert math.atan2(d[0], d[2]) == pytest.approx(math.atan(0.1), abs=direction_bound(DEFAULT))
    assert force_to_channels(np.array([0.0, 0.0, 1e3]), 0.0, DEFAULT)[2] == 1900


@pytest.mark.parametrize("u", [[1.0, 1.0, -3.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
def test_no_upward_component_gives_level_zero_throttle(u: list[float]) -> None:
    ch = force_to_channels(np.array(u), 0.3, DEFAULT)
    assert ch[:4] == (1500, 1500, 1100, 1500)
    tg = stabilize_targets(ch, DEFAULT)
    assert (tg.roll, tg.pitch, tg.throttle) == (0.0, 0.0, 0.0)


def test_inverse_helpers() -> None:
    ch = RcChannelMap(1)
    assert stick_to_pwm(0.0, ch) == 1500
    assert stick_to_pwm(1.0, ch) == 1900 and stick_to_pwm(-1.0, ch) == 1100
    assert stick_to_pwm(1e-4, ch) == 1500  # under half a us past the dead zone: trim
    assert stick_to_pwm(1.5 / 380, ch) == 1522 and stick_to_pwm(-1.5 / 380, ch) == 1478
    assert stick_to_pwm(0.5, RcChannelMap(1, reversed=True)) == 1290
    assert throttle_to_pwm(0.35, DEFAULT) == 1500
    assert throttle_to_pwm(0.61875, DEFAULT) == 1700
    assert throttle_to_pwm(0.0, DEFAULT) == 1100 and throttle_to_pwm(1.0, DEFAULT) == 1900
    assert throttle_to_pwm(0.0, CUSTOM) == 2000  # reversed throttle


def test_channel_layout_and_release() -> None:
    ch = force_to_channels(np.array([0.5, 0.2, 8.0]), 0.0, CUSTOM)
    assert ch[4:8] == (65535,) * 4 and ch[8:] == (0,) * 10
    assert ch[3] == 1510  # yaw held at its trim
    assert release_channels() == (0,) * 8 + (65534,) * 10
    tg = stabilize_targets(release_channels(), DEFAULT)
    assert (tg.roll, tg.pitch, tg.throttle, tg.yaw_rate) == (0.0, 0.0, 0.0, 0.0)


def test_rc_override_on_the_wire() -> None:
    """pymavlink MAVLink 2: our override packs to 30 B (channels 9-18 zero are truncated,
    docs/protocols.md) and decodes to the same 18 values; a release packs to 50 B."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    ch = force_to_channels(np.array([1.0, 0.5, 7.0]), 0.3, DEFAULT)
    buf = mav.rc_channels_override_encode(1, 1, *ch).pack(mav)
    assert len(buf) == 30
    msg = mav.decode(bytearray(buf))
    assert tuple(getattr(msg, f"chan{i}_raw") for i in range(1, 19)) == ch
    assert len(mav.rc_channels_override_encode(1, 1, *release_channels()).pack(mav)) == 50


def test_actuation_stage() -> None:
    act = Actuation([DEFAULT, CUSTOM])
    force = np.array([[1.0, 0.0, 7.0], [0.0, -1.0, 12.0]])
    heads = np.array([0.1, -2.0])
    cmds = act.command(2.5, force, heads)
    assert [type(c) for c in cmds] == [RcCommand, RcCommand]
    assert [c.vehicle for c in cmds] == ["uav1", "uav2"] and all(c.t == 2.5 for c in cmds)
    assert cmds[0].channels == force_to_channels(force[0], 0.1, DEFAULT)
    assert cmds[1].channels == force_to_channels(force[1], -2.0, CUSTOM)
    cmds = act.command(3.0, force, heads, thrust_factor_estimate=[0.9, 0.8])
    assert cmds[1].channels == force_to_channels(force[1], -2.0, CUSTOM, 0.8)
    with pytest.raises(ValueError):
        Actuation([DEFAULT], names=("uav1", "uav2"))
    with pytest.raises(ValueError):
        force_to_channels(np.array([np.nan, 0.0, 1.0]), 0.0, DEFAULT)


def test_delivered_thrust_consistent_with_targets() -> None:
    ch = force_to_channels(np.array([0.0, 0.0, 10.0]), 0.0, DEFAULT)
    tg = stabilize_targets(ch, DEFAULT)
    assert delivered_thrust(tg.throttle, 0.0, DEFAULT, FULL) == pytest.approx(10.0, rel=0.005)
