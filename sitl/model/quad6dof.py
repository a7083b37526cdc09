"""A quadrotor as a 6-DoF rigid body with four rotors, the body ArduPilot's own firmware flies
(sitl/world/firmware_world.py): the firmware's motor PWM in, thrust and drag torque out.

Frames: the body frame is ArduPilot's FRD (x forward, y right, z down), the attitude a unit
quaternion (w, x, y, z) body FRD -> NED; the body's translation is the elastic plant's
(sitl/model/elastic.py, world frame ENU z up), its thrust along the body's -z axis.

Rotors, quad X in ArduPilot's motor order (libraries/AP_Motors/AP_MotorsMatrix.cpp
``setup_quad_matrix``, MOTOR_FRAME_TYPE_X; libraries/SITL/SIM_Frame.cpp ``quad_x_motors``):
motor 1 at 45 deg (front right), 2 at -135 deg (back left), 3 at -45 deg (front left), 4 at
135 deg (back right), angles from the nose toward the right, at half the diagonal; 1 and 2
spin counter-clockwise seen from above (yaw factor +1: their drag torque yaws the body to
the right, NED yaw positive), 3 and 4 clockwise (-1).

Each rotor (the motor model, all numbers from the config, `quad_params`):
- the actuator a = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN) and its thrust range
  x = (a - MOT_SPIN_MIN) / (MOT_SPIN_MAX - MOT_SPIN_MIN) clamped to [0, 1]: the firmware
  outputs a = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) x for a thrust demand
  (AP_Motors_Thrust_Linearization.cpp ``thrust_to_actuator``);
- its steady thrust T_max_i (1 - e) x + e x^2 (the propulsion's curve, e the true expo:
  `sim.vehicles[k].thrust_expo`, 0.65 the one MOT_THST_EXPO linearises) times the battery's
  `thrust_fraction`, T_max_i = thrust_max / 4; so the firmware's throttle (thrust demand) h
  gives the total thrust h thrust_max, and the hover throttle MOT_THST_HOVER = m g /
  thrust_max of what the vehicle carries;
- a first-order lag: T_i' = (T_cmd_i - T_i) / tau (`sim.firmware.motor_time_constant`);
- drag torque about body z: yaw_factor_i k_q T_i (k_q `sim.firmware.yaw_torque_ratio`, m).

Rotation: J w' = tau - w x J w (J diagonal, body FRD), q' = q (0, w) / 2, with the rotors'
torque sum_i r_i x (0, 0, -T_i) + yaw torques, and on the floor the landing gear's: a
tilt spring k (u x g) and damper -c w (u the body's up axis, g the world's up, both in the
body frame), scaled by the share of the weight the floor carries (`gear` in 0..1).

Every function here is plain float code on flat arrays (compiled by `sitl.model.compiled`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl.model.arducopter import actuator_thrust, thrust_fraction
from sitl.model.compiled import compiled

__all__ = [
    "MOTOR_ANGLES",
    "N_BODY",
    "N_CONST",
    "YAW_FACTORS",
    "BodyKernels",
    "QuadParams",
    "body_derivative",
    "body_up",
    "compiled_body",
    "level_quaternion",
    "quad_constants",
    "rotor_thrust",
    "specific_force",
]

MOTOR_ANGLES = (45.0, -135.0, -45.0, 135.0)
"""deg from the nose toward the right, motors 1-4 of quad X (AP_MotorsMatrix.cpp)."""
YAW_FACTORS = (1.0, 1.0, -1.0, -1.0)
"""AP_MOTORS_MATRIX_YAW_FACTOR_CCW (1) / _CW (-1) of motors 1-4."""

N_BODY = 11
"""Floats of one body's state: q (w, x, y, z), w (FRD, rad/s), the rotors' thrusts T_1..4 (N)."""


@dataclass(frozen=True)
class QuadParams:
    """One vehicle's body and rotors (SI units; body frame FRD).

    mass: kg.  inertia: (Jx, Jy, Jz) kg m^2.  arm: m, rotor distance from the centre (half
    the diagonal).  thrust_max: N, all four rotors at full thrust, full battery.  expo: the
    propulsion's thrust curve.  spin_min, spin_max: MOT_SPIN_MIN/MAX.  pwm_min, pwm_max: the
    motors' PWM range (MOT_PWM_MIN/MAX).  tau: s, rotor lag.  yaw_ratio: m, drag torque per
    thrust.  loss_per_minute: the battery's thrust loss.  gear_stiffness: N m/rad and
    gear_damping: N m s, the landing gear's resistance to tilting on the floor.
    """

    mass: float
    inertia: tuple[float, float, float]
    arm: float
    thrust_max: float
    expo: float
    spin_min: float
    spin_max: float
    pwm_min: float
    pwm_max: float
    tau: float
    yaw_ratio: float
    loss_per_minute: float
    gear_stiffness: float
    gear_damping: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ValueError(
                f"need 0 <= spin_min < spin_max <= 1, got {self.spin_min}, {self.spin_max}"
            )
        if not self.pwm_min < self.pwm_max:
            raise ValueError(f"need pwm_min < pwm_max, got {self.pwm_min}, {self.pwm_max}")


N_CONST = 27
"""Floats of `quad_constants`."""


def quad_constants(p: QuadParams) -> np.ndarray:
    """The kernels' constants, (N_CONST,): mass, Jx, Jy, Jz, the thrust of one rotor at full
    throttle, expo, spin_min, spin_max, pwm_min, pwm_max, tau, yaw_ratio, the battery's loss
    per minute, gear stiffness, gear damping, the rotors' (x, y) positions (FRD, 8), their
    yaw factors (4)."""
    xy: list[float] = []
    for angle in MOTOR_ANGLES:
        a = math.radians(angle)
        xy += [p.arm * math.cos(a), p.arm * math.sin(a)]
    head = [p.mass, *p.inertia, p.thrust_max / 4.0, p.expo, p.spin_min, p.spin_max]
    head += [p.pwm_min, p.pwm_max, p.tau, p.yaw_ratio, p.loss_per_minute]
    head += [p.gear_stiffness, p.gear_damping]
    return np.array([*head, *xy, *YAW_FACTORS], dtype=float)


def rotor_thrust(pwm: float, t: float, c: np.ndarray) -> float:
    """The steady thrust (N) a rotor driven at `pwm` (us) delivers at time t (s of flight):
    see the module docstring (below MOT_SPIN_MIN, and with the output off, none)."""
    a = (pwm - c[8]) / (c[9] - c[8])
    x = (a - c[6]) / (c[7] - c[6])
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    return c[4] * actuator_thrust(x, c[5]) * thrust_fraction(t, c[12])


def _rotation(s: np.ndarray, o: int) -> tuple[float, ...]:
    """R (body FRD -> NED), row-major, of the unit quaternion s[o:o + 4] (w, x, y, z)."""
    w, x, y, z = s[o], s[o + 1], s[o + 2], s[o + 3]
    return (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )


def body_up(s: np.ndarray, o: int) -> tuple[float, float, float]:
    """The body's up axis (-z FRD, the thrust's direction) in the world frame ENU, of the
    quaternion s[o:o + 4]: -R e3 in NED, (N, E, D) -> (E, N, -D)."""
    r = _rotation(s, o)
    return -r[5], -r[2], r[8]


def specific_force(
    s: np.ndarray, o: int, ax: float, ay: float, az: float, g: float
) -> tuple[float, float, float]:
    """What the accelerometer reads, body FRD (m/s^2): R^T (a - g) in NED of the body's
    acceleration (ax, ay, az) ENU (at rest on the floor (0, 0, -g))."""
    r = _rotation(s, o)
    n, e, d = ay, ax, -az - g
    return (
        r[0] * n + r[3] * e + r[6] * d,
        r[1] * n + r[4] * e + r[7] * d,
        r[2] * n + r[5] * e + r[8] * d,
    )


def body_derivative(
    s: np.ndarray, o: int, cmd: np.ndarray, m: int, c: np.ndarray, gear: float, d: np.ndarray
) -> None:
    """d[o:o + N_BODY] = the time derivative of the body s[o:o + N_BODY] (q, w, T_1..4) with
    the rotors driven toward cmd[m:m + 4] (N) and the floor carrying the share `gear` of the
    weight (module docstring)."""
    q0, q1, q2, q3 = s[o], s[o + 1], s[o + 2], s[o + 3]
    w0, w1, w2 = s[o + 4], s[o + 5], s[o + 6]
    tx, ty, tz = 0.0, 0.0, 0.0
    for i in range(4):
        thrust = s[o + 7 + i]
        x, y = c[15 + 2 * i], c[16 + 2 * i]
        # r x (0, 0, -T) = (-y T, x T, 0); drag torque yaw_factor k_q T about z
        tx -= y * thrust
        ty += x * thrust
        tz += c[23 + i] * c[11] * thrust
        d[o + 7 + i] = (cmd[m + i] - thrust) / c[10]
    if gear > 0.0:
        # world up in the body frame: R^T (0, 0, -1) = -(R[2, 0], R[2, 1], R[2, 2]); body up
        # (0, 0, -1); the spring turns one toward the other: u x g = (g1, -g0, 0)
        r = _rotation(s, o)
        g0, g1 = -r[6], -r[7]
        tx += gear * (c[13] * g1 - c[14] * w0)
        ty += gear * (-c[13] * g0 - c[14] * w1)
        tz -= gear * c[14] * w2
    jx, jy, jz = c[1], c[2], c[3]
    d[o + 4] = (tx - (w1 * jz * w2 - w2 * jy * w1)) / jx
    d[o + 5] = (ty - (w2 * jx * w0 - w0 * jz * w2)) / jy
    d[o + 6] = (tz - (w0 * jy * w1 - w1 * jx * w0)) / jz
    # q' = q (0, w) / 2
    d[o] = 0.5 * (-q1 * w0 - q2 * w1 - q3 * w2)
    d[o + 1] = 0.5 * (q0 * w0 + q2 * w2 - q3 * w1)
    d[o + 2] = 0.5 * (q0 * w1 + q3 * w0 - q1 * w2)
    d[o + 3] = 0.5 * (q0 * w2 + q1 * w1 - q2 * w0)


def level_quaternion(heading: float) -> tuple[float, float, float, float]:
    """(w, x, y, z), body FRD -> NED, of a level body whose nose points along `heading` (rad,
    ENU, from world x toward y): NED yaw pi/2 - heading."""
    yaw = 0.5 * math.pi - heading
    return math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)


@dataclass(frozen=True)
class BodyKernels:
    """This module's functions compiled (`compiled_body`), for the kernels that use them."""

    rotor_thrust: Callable[..., float]
    body_up: Callable[..., tuple[float, float, float]]
    body_derivative: Callable[..., None]
    specific_force: Callable[..., tuple[float, float, float]]


@functools.cache
def compiled_body() -> BodyKernels:
    """`rotor_thrust`, `body_up`, `body_derivative` and `specific_force` compiled (with the
    thrust curve of sitl/model/arducopter.py)."""
    rotation = compiled(_rotation)
    return BodyKernels(
        rotor_thrust=compiled(
            rotor_thrust,
            actuator_thrust=compiled(actuator_thrust),
            thrust_fraction=compiled(thrust_fraction),
        ),
        body_up=compiled(body_up, _rotation=rotation),
        body_derivative=compiled(body_derivative, _rotation=rotation),
        specific_force=compiled(specific_force, _rotation=rotation),
    )
