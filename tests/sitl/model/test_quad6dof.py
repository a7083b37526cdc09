"""The 6-DoF quadrotor body the firmware flies (sitl/model/quad6dof.py) in its world
(sitl/world/firmware_world.py): ArduPilot's quad X motor order and spin directions, the
thrust curve the firmware linearises, the IMU in FRD, NED about the arena's origin, the
compiled kernel against its plain Python."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sitl.config import load_world_config
from sitl.model.arducopter import thrust_actuator
from sitl.model.params import quad_params
from sitl.model.quad6dof import MOTOR_ANGLES, YAW_FACTORS, quad_constants, rotor_thrust
from sitl.world.firmware_world import FirmwareWorld

CFG = load_world_config(None)
G = CFG.system.gravity


def _pwm_for(thrust_fraction: float) -> float:
    """The PWM ArduPilot outputs for a thrust demand (AP_Motors_Thrust_Linearization.cpp
    ``thrust_to_actuator``: spin_min + (spin_max - spin_min) * the expo curve's root), on the
    config's MOT_PWM range 1000-2000 and the default MOT_SPIN_MIN/MAX 0.15/0.95."""
    return 1000.0 + 1000.0 * (0.15 + 0.8 * thrust_actuator(thrust_fraction, 0.65))


def _reading(world: FirmwareWorld, k: int = 0) -> dict:
    return json.loads(world.sensors(k))


def test_the_firmwares_throttle_is_the_thrust_fraction() -> None:
    """The body's propulsion has the curve MOT_THST_EXPO linearises: the firmware's thrust
    demand h (through its PWM) gives h thrust_max / 4 per rotor (to float rounding)."""
    c = quad_constants(quad_params(CFG, 0))
    for h in (0.0, 0.2, 0.5, 0.8, 1.0):
        assert rotor_thrust(_pwm_for(h), 0.0, c, 0) == pytest.approx(h * 32.0 / 4, abs=1e-9)
    assert rotor_thrust(1100.0, 0.0, c, 0) == 0.0  # below MOT_SPIN_MIN (armed idle 1100)
    assert rotor_thrust(0.0, 0.0, c, 0) == 0.0  # output off
    # the battery's drain: 2 % of thrust a minute
    assert rotor_thrust(_pwm_for(0.5), 60.0, c, 0) == pytest.approx(0.98 * 4.0, rel=1e-12)


def test_motor_order_and_spin_are_ardupilots_quad_x() -> None:
    """AP_MotorsMatrix.cpp setup_quad_matrix, X: 1 front right, 2 back left, 3 front left,
    4 back right; 1 and 2 counter-clockwise (their drag yaws the body right)."""
    c = quad_constants(quad_params(CFG, 0))
    xy = [(c[17 + 2 * i], c[18 + 2 * i]) for i in range(4)]
    assert [(x > 0, y > 0) for x, y in xy] == [(True, True), (False, False), (True, False),
                                               (False, True)]  # fmt: skip
    assert MOTOR_ANGLES == (45.0, -135.0, -45.0, 135.0) and YAW_FACTORS == (1, 1, -1, -1)
    assert all(math.hypot(x, y) == pytest.approx(0.175) for x, y in xy)


@pytest.mark.parametrize(
    ("boost", "axis", "sign"),
    [
        ((0, 1, 1, 0), 0, 1.0),  # left rotors (2, 3) up: rolls right, p > 0
        ((1, 0, 1, 0), 1, 1.0),  # front rotors (1, 3) up: pitches the nose up, q > 0
        ((1, 1, 0, 0), 2, 1.0),  # counter-clockwise rotors (1, 2) up: yaws right, r > 0
    ],
)
def test_a_rotor_difference_turns_the_body_as_the_firmware_expects(boost, axis, sign) -> None:
    world = FirmwareWorld(CFG)
    hover = _pwm_for(0.6)
    for _ in range(world.rate):  # 1 s at 60 % throttle: off the floor, level
        world.advance([[hover] * 4, [0] * 4])
    gyro0 = np.array(_reading(world)["imu"]["gyro"])
    for _ in range(world.rate // 20):
        world.advance([[hover + 40 * b for b in boost], [0] * 4])
    gyro = np.array(_reading(world)["imu"]["gyro"]) - gyro0
    assert sign * gyro[axis] > 0.02  # rad/s after 50 ms
    # the other axes: noise only (sim.firmware.gyro_noise 0.001 rad/s, twice: 5 sigma)
    assert max(abs(gyro[i]) for i in range(3) if i != axis) < 0.007


def test_at_rest_on_the_floor_the_imu_reads_minus_g_along_body_z() -> None:
    world = FirmwareWorld(CFG)
    for _ in range(world.rate):
        world.advance([[1100] * 4, [1100] * 4])  # armed idle: no thrust
    r = _reading(world)
    accel = np.array(r["imu"]["accel_body"])
    # noise 0.02 m/s^2 per axis (sim.firmware.accel_noise): 5 sigma
    assert accel == pytest.approx([0.0, 0.0, -G], abs=0.1)
    assert np.array(r["imu"]["gyro"]) == pytest.approx([0, 0, 0], abs=0.005)
    # NED about the arena's origin: uav1 at +1.5 m along world x (east), on its gear
    assert r["position"] == pytest.approx([0.0, 1.5, -0.1], abs=2e-3)
    # sim.headings 0: the nose along world x = east, NED yaw 90 deg
    w, _, _, z = r["quaternion"]
    assert 2 * math.degrees(math.atan2(z, w)) == pytest.approx(90.0, abs=1e-6)


def test_hover_thrust_holds_the_vehicle_and_its_imu_reads_the_thrust() -> None:
    """Thrust equal to the weight (throttle m g / thrust_max) keeps a lifted vehicle still;
    the accelerometer reads thrust / m along -z body."""
    world = FirmwareWorld(CFG)
    m = world.bodies[0].mass
    for _ in range(world.rate * 4 // 10):  # 0.4 s at 60 %: climbing, the cable still slack
        world.advance([[_pwm_for(0.6)] * 4, [0] * 4])
    z0 = world.truth()["uav1"][0][2]
    hover = _pwm_for(m * G / 32.0)
    for _ in range(world.rate // 4):  # the rotors settle (time constant 0.02 s)
        world.advance([[hover] * 4, [0] * 4])
    r = _reading(world)
    vz = r["velocity"][2]
    for _ in range(world.rate // 4):
        world.advance([[hover] * 4, [0] * 4])
    # the vertical speed it had stays (no net force), the cable slack below 1.3 m
    assert vz < -0.5
    assert json.loads(world.sensors(0))["velocity"][2] == pytest.approx(vz, abs=0.01)
    assert z0 < world.truth()["uav1"][0][2] < 1.3
    assert r["imu"]["accel_body"][2] == pytest.approx(-G, abs=0.1)


def test_the_compiled_kernel_is_its_uncompiled_self() -> None:
    """The world's frame kernel compiled against `uncompiled` of it (numba's py_func all the
    way down), 40 frames with uneven rotors and both bodies off the floor: the same IEEE
    operations, but the C library's sqrt/pow may differ from CPython's in the last bit and
    RK4 carries it along, so 1e-12 relative (1e-12 absolute near zero)."""
    plain, fast = FirmwareWorld(CFG, plain=True), FirmwareWorld(CFG)
    assert plain.s == pytest.approx(fast.s, rel=1e-12, abs=1e-12)  # the 0.5 s settling too
    pwm = [[1700, 1650, 1720, 1600], [1500, 1560, 1480, 1530]]
    for _ in range(40):
        plain.advance(pwm)
        fast.advance(pwm)
    assert fast.s == pytest.approx(plain.s, rel=1e-12, abs=1e-12)
