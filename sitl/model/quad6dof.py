"""A quadrotor as a 6-DoF rigid body with four rotors, the body ArduPilot's own firmware flies
(sitl/world/firmware_world.py): the firmware's motor PWM in, thrust and drag torque out.

Frames: the body frame is ArduPilot's FRD (x forward, y right, z down), the attitude a unit
quaternion (x, y, z, w) body FRD -> NED (mocap/geometry.py's order; the JSON interface sends
it as (w, x, y, z)); the body's translation is the elastic plant's (sitl/model/elastic.py,
world frame ENU z up), its thrust along the body's -z axis.

Rotors, quad X in ArduPilot's motor order (libraries/AP_Motors/AP_MotorsMatrix.cpp
``setup_quad_matrix``, MOTOR_FRAME_TYPE_X; libraries/SITL/SIM_Frame.cpp ``quad_x_motors``):
motor 1 at 45 deg (front right), 2 at -135 deg (back left), 3 at -45 deg (front left), 4 at
135 deg (back right), angles from the nose toward the right, at half the diagonal; 1 and 2
spin counter-clockwise seen from above (yaw factor +1: their drag torque yaws the body to
the right, NED yaw positive), 3 and 4 clockwise (-1).

Each rotor (the motor model, all numbers from the config, `sitl.model.params.quad_params`):
- the actuator a = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN) and its thrust range
  x = (a - MOT_SPIN_MIN) / (MOT_SPIN_MAX - MOT_SPIN_MIN) clamped to [0, 1]: the firmware
  outputs a = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) x for a thrust demand
  (AP_Motors_Thrust_Linearization.cpp ``thrust_to_actuator``);
- its steady thrust T_max_i ((1 - e) x + e x^2) (the propulsion's curve, e the true expo:
  `sim.vehicles[k].thrust_expo`, 0.65 the one MOT_THST_EXPO linearises;
  sitl/model/arducopter.py's `actuator_thrust`) times the battery's `thrust_fraction`,
  T_max_i = thrust_max / 4; so the firmware's throttle (thrust demand) h gives the total
  thrust h thrust_max, and the hover throttle MOT_THST_HOVER = m g / thrust_max;
- a first-order lag: T_i' = (T_cmd_i - T_i) / tau (`sim.firmware.motor_time_constant`);
- drag torque about body z: yaw_factor_i k_q T_i (k_q `sim.firmware.yaw_torque_ratio`, m).

Rotation: J w' = tau - w x J w (J diagonal, body FRD), q' = q (w, 0) / 2, with the rotors'
torque sum_i r_i x (0, 0, -T_i) + yaw torques, and on the floor the landing gear's: a
tilt spring k (u x g) and damper -c w (u the body's up axis, g the world's up, both in the
body frame), scaled by the share of the weight the floor carries (`gear_share`).

Every function here is a kernel (sitl/kernels.py): plain floats on flat arrays, its constants
`quad_constants` at an offset `o` of the caller's constant array, unpacked by name
(`_body_constants`); the rotations are mocap/geometry.py's `quat_axis` and `quat_multiply`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mocap.geometry import quat_axis, quat_from_yaw, quat_multiply
from sitl.kernels import compiled
from sitl.model.arducopter import actuator_thrust, thrust_fraction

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
    "gear_share",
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
"""Floats of one body's state: q (x, y, z, w), w (FRD, rad/s), the rotors' thrusts T_1..4 (N)."""


@dataclass(frozen=True)
class QuadParams:
    """One vehicle's body and rotors (SI units; body frame FRD).

    mass: kg.  inertia: (Jx, Jy, Jz) kg m^2.  arm: m, rotor distance from the centre (half
    the diagonal).  thrust_max: N, all four rotors at full thrust, full battery.  expo: the
    propulsion's thrust curve.  spin_min, spin_max: MOT_SPIN_MIN/MAX.  pwm_min, pwm_max: the
    motors' PWM range (MOT_PWM_MIN/MAX).  tau: s, rotor lag.  yaw_ratio: m, drag torque per
    thrust.  loss_per_minute: the battery's thrust loss.  gear_stiffness: N m/rad and
    gear_damping: N m s, the landing gear's resistance to tilting on the floor.
    rest_height: m, the body's height resting on its gear, and ground_stiffness: N/m, the
    floor's (the elastic plant's contact): the share of the weight the floor carries.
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
    rest_height: float
    ground_stiffness: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ValueError(
                f"need 0 <= spin_min < spin_max <= 1, got {self.spin_min}, {self.spin_max}"
            )
        if not self.pwm_min < self.pwm_max:
            raise ValueError(f"need pwm_min < pwm_max, got {self.pwm_min}, {self.pwm_max}")


N_CONST = 29
"""Floats of `quad_constants`."""


def quad_constants(p: QuadParams) -> np.ndarray:
    """The kernels' constants, (N_CONST,), in `_body_constants`' order, then the rotors' (x,
    y) positions (FRD, 8) and their yaw factors (4) (`_rotor_constants`)."""
    xy: list[float] = []
    for angle in MOTOR_ANGLES:
        a = math.radians(angle)
        xy += [p.arm * math.cos(a), p.arm * math.sin(a)]
    head = [p.mass, *p.inertia, p.thrust_max / 4.0, p.expo, p.spin_min, p.spin_max]
    head += [p.pwm_min, p.pwm_max, p.tau, p.yaw_ratio, p.loss_per_minute]
    head += [p.gear_stiffness, p.gear_damping, p.rest_height, p.ground_stiffness]
    return np.array([*head, *xy, *YAW_FACTORS], dtype=float)


def _body_constants(c: np.ndarray, o: int) -> tuple[float, ...]:
    """(m, J_x, J_y, J_z, T_max per rotor, e, spin_min, spin_max, pwm_min, pwm_max, tau,
    k_q, battery loss per minute, gear stiffness, gear damping, rest height, floor
    stiffness) of the constants at c[o:]."""
    return (
        c[o], c[o + 1], c[o + 2], c[o + 3], c[o + 4], c[o + 5], c[o + 6], c[o + 7], c[o + 8],
        c[o + 9], c[o + 10], c[o + 11], c[o + 12], c[o + 13], c[o + 14], c[o + 15], c[o + 16],
    )  # fmt: skip


def _rotor_constants(c: np.ndarray, o: int, i: int) -> tuple[float, float, float]:
    """Rotor i's (x, y) position (m, FRD) and yaw factor, of the constants at c[o:]."""
    return c[o + 17 + 2 * i], c[o + 18 + 2 * i], c[o + 25 + i]


def _quat(s: np.ndarray, o: int) -> tuple[float, float, float, float]:
    """The body's attitude (x, y, z, w), FRD -> NED, of the body state at s[o:]."""
    return s[o], s[o + 1], s[o + 2], s[o + 3]


def rotor_thrust(pwm: float, t: float, c: np.ndarray, o: int) -> float:
    """The steady thrust (N) a rotor driven at `pwm` (us) delivers at time t (s of flight)
    (module docstring; below MOT_SPIN_MIN, and with the output off, none)."""
    _, _, _, _, rotor_max, e, spin_min, spin_max, pwm_min, pwm_max, _, _, loss, _, _, _, _ = (
        _body_constants(c, o)
    )
    a = (pwm - pwm_min) / (pwm_max - pwm_min)
    x = (a - spin_min) / (spin_max - spin_min)
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    return rotor_max * actuator_thrust(x, e) * thrust_fraction(t, loss)


def body_up(s: np.ndarray, o: int) -> tuple[float, float, float]:
    """The body's up axis (-z FRD, the thrust's direction) in the world frame ENU: -R e3 in
    NED, (N, E, D) -> (E, N, -D)."""
    z = quat_axis(_quat(s, o), 2)
    return -z[1], -z[0], z[2]


def specific_force(
    s: np.ndarray, o: int, ax: float, ay: float, az: float, g: float
) -> tuple[float, float, float]:
    """What the accelerometer reads, body FRD (m/s^2): R^T (a - g) in NED of the body's
    acceleration (ax, ay, az) ENU (at rest on the floor (0, 0, -g))."""
    q = _quat(s, o)
    n, e, d = ay, ax, -az - g
    c0, c1, c2 = quat_axis(q, 0), quat_axis(q, 1), quat_axis(q, 2)
    return (
        c0[0] * n + c0[1] * e + c0[2] * d,
        c1[0] * n + c1[1] * e + c1[2] * d,
        c2[0] * n + c2[1] * e + c2[2] * d,
    )


def gear_share(height: float, g: float, c: np.ndarray, o: int) -> float:
    """The share (0..1) of the body's weight the floor carries at `height` (m): the floor's
    penalty force k_g (rest - height) over m g (the elastic plant's contact, no damping)."""
    m, _, _, _, _, _, _, _, _, _, _, _, _, _, _, rest, k_floor = _body_constants(c, o)
    depth = rest - height
    if depth <= 0.0:
        return 0.0
    share = k_floor * depth / (m * g)
    return 1.0 if share > 1.0 else share


def body_derivative(
    s: np.ndarray,
    o: int,
    cmd: np.ndarray,
    m: int,
    c: np.ndarray,
    oc: int,
    gear: float,
    d: np.ndarray,
) -> None:
    """d[o:o + N_BODY] = the time derivative of the body s[o:o + N_BODY] (q, w, T_1..4) with
    the rotors driven toward cmd[m:m + 4] (N), its constants at c[oc:] and the floor carrying
    the share `gear` of the weight (module docstring)."""
    _, jx, jy, jz, _, _, _, _, _, _, tau, k_q, _, k_gear, c_gear, _, _ = _body_constants(c, oc)
    q = _quat(s, o)
    w0, w1, w2 = s[o + 4], s[o + 5], s[o + 6]
    tx, ty, tz = 0.0, 0.0, 0.0
    for i in range(4):
        thrust = s[o + 7 + i]
        x, y, yaw_factor = _rotor_constants(c, oc, i)
        # r x (0, 0, -T) = (-y T, x T, 0); drag torque yaw_factor k_q T about z
        tx -= y * thrust
        ty += x * thrust
        tz += yaw_factor * k_q * thrust
        d[o + 7 + i] = (cmd[m + i] - thrust) / tau
    if gear > 0.0:
        # world up in the body frame: R^T (0, 0, -1) = -(R[2, 0], R[2, 1], R[2, 2]); body up
        # (0, 0, -1); the spring turns one toward the other: u x g = (g1, -g0, 0)
        g0, g1 = -quat_axis(q, 0)[2], -quat_axis(q, 1)[2]
        tx += gear * (k_gear * g1 - c_gear * w0)
        ty += gear * (-k_gear * g0 - c_gear * w1)
        tz -= gear * c_gear * w2
    d[o + 4] = (tx - (w1 * jz * w2 - w2 * jy * w1)) / jx
    d[o + 5] = (ty - (w2 * jx * w0 - w0 * jz * w2)) / jy
    d[o + 6] = (tz - (w0 * jy * w1 - w1 * jx * w0)) / jz
    dq = quat_multiply(q, (w0, w1, w2, 0.0))  # q' = q (w, 0) / 2
    for i in range(4):
        d[o + i] = 0.5 * dq[i]


def level_quaternion(heading: float) -> tuple[float, float, float, float]:
    """(x, y, z, w), body FRD -> NED, of a level body whose nose points along `heading` (rad,
    ENU, from world x toward y): NED yaw pi/2 - heading."""
    return quat_from_yaw(0.5 * math.pi - heading)


class BodyKernels(NamedTuple):
    """This module's kernels compiled (`compiled_body`), for the kernels that call them."""

    rotor_thrust: Callable[..., float]
    body_up: Callable[..., tuple[float, float, float]]
    gear_share: Callable[..., float]
    body_derivative: Callable[..., None]
    specific_force: Callable[..., tuple[float, float, float]]


@functools.cache
def compiled_body() -> BodyKernels:
    """`rotor_thrust`, `body_up`, `gear_share`, `body_derivative` and `specific_force`
    compiled, with sitl/model/arducopter.py's thrust curve and mocap/geometry.py's
    rotations."""
    axis, quat = compiled(quat_axis), compiled(_quat)
    constants = compiled(_body_constants)
    return BodyKernels(
        rotor_thrust=compiled(
            rotor_thrust,
            _body_constants=constants,
            actuator_thrust=compiled(actuator_thrust),
            thrust_fraction=compiled(thrust_fraction),
        ),
        body_up=compiled(body_up, quat_axis=axis, _quat=quat),
        gear_share=compiled(gear_share, _body_constants=constants),
        body_derivative=compiled(
            body_derivative,
            _body_constants=constants,
            _rotor_constants=compiled(_rotor_constants),
            _quat=quat,
            quat_axis=axis,
            quat_multiply=compiled(quat_multiply),
        ),
        specific_force=compiled(specific_force, quat_axis=axis, _quat=quat),
    )
