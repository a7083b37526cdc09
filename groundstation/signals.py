"""The frozen records that flow along the loop's arrows (see docs/architecture.md).

World frame z up (the papers' e3), SI units; vehicle arrays are indexed 0 for uav1, 1 for
uav2. Every record carries `t`, the loop clock's time in seconds.

Their `__init__`s are written out: the generated one of a frozen dataclass sets each field
through `object.__setattr__`, twice as slow, and these are built several times a tick
(tests/groundstation/test_signals.py checks that each matches its fields).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RC_CHANNEL_COUNT", "ControlOutput", "RcCommand", "Setpoint", "SystemState"]

RC_CHANNEL_COUNT = 18


@dataclass(frozen=True)
class SystemState:
    """The estimator's view of the quadrotors-bar system (the state z of (1)).

    p, v: bar centre of mass position (m) and velocity (m/s).  n: bar unit vector (the
    bar's body axis along its length).  omega: bar angular velocity (rad/s), n^T omega = 0.
    p_uav, v_uav: (2, 3) vehicle positions and velocities.  yaw_uav: (2,) vehicle headings
    (rad, about world z from world x).  cable_dirs: (2, 3) the unit vectors n_i of (3),
    from the bar's attachment point to the vehicle.  capture_time: s, loop clock, of the
    mocap frame the state was estimated from (before latency compensation).
    valid: False until every body has been seen (and while any is lost).
    """

    t: float
    capture_time: float
    p: np.ndarray
    v: np.ndarray
    n: np.ndarray
    omega: np.ndarray
    p_uav: np.ndarray
    v_uav: np.ndarray
    yaw_uav: np.ndarray
    cable_dirs: np.ndarray
    valid: bool = True

    def __init__(
        self,
        t: float,
        capture_time: float,
        p: np.ndarray,
        v: np.ndarray,
        n: np.ndarray,
        omega: np.ndarray,
        p_uav: np.ndarray,
        v_uav: np.ndarray,
        yaw_uav: np.ndarray,
        cable_dirs: np.ndarray,
        valid: bool = True,
    ) -> None:
        d = self.__dict__
        d["t"] = t
        d["capture_time"] = capture_time
        d["p"] = p
        d["v"] = v
        d["n"] = n
        d["omega"] = omega
        d["p_uav"] = p_uav
        d["v_uav"] = v_uav
        d["yaw_uav"] = yaw_uav
        d["cable_dirs"] = cable_dirs
        d["valid"] = valid


@dataclass(frozen=True)
class Setpoint:
    """The desired bar pose: position p* (m) and unit attitude n*: horizontal for the PID law
    (P&D Remark 1), any R̄_L e1 for the admittance law (T Table I tilts it by π/8); and its
    rate, which gives the law's v_i* = v* + d_i dn*/dt while the set-point moves."""

    t: float
    p: np.ndarray
    n: np.ndarray
    v: np.ndarray | None = None  # dp*/dt, m/s (None: a still set-point)
    n_dot: np.ndarray | None = None  # dn*/dt, 1/s

    def __init__(
        self,
        t: float,
        p: np.ndarray,
        n: np.ndarray,
        v: np.ndarray | None = None,
        n_dot: np.ndarray | None = None,
    ) -> None:
        d = self.__dict__
        d["t"] = t
        d["p"] = p
        d["n"] = n
        d["v"] = v
        d["n_dot"] = n_dot


@dataclass(frozen=True)
class ControlOutput:
    """What a controller commands: each vehicle's 3-D force (N, world frame), plus the
    internal quantities worth logging.

    force: (2, 3).  integral: (2,) the integral states xi_i of (42)-(43) (zeros for a law
    without them).  position_error: (2, 3) p_i - p_i*.  velocity_error: (2, 3) v_i - v_i*.
    """

    t: float
    force: np.ndarray
    integral: np.ndarray
    position_error: np.ndarray
    velocity_error: np.ndarray

    def __init__(
        self,
        t: float,
        force: np.ndarray,
        integral: np.ndarray,
        position_error: np.ndarray,
        velocity_error: np.ndarray,
    ) -> None:
        d = self.__dict__
        d["t"] = t
        d["force"] = force
        d["integral"] = integral
        d["position_error"] = position_error
        d["velocity_error"] = velocity_error


@dataclass(frozen=True)
class RcCommand:
    """One RC_CHANNELS_OVERRIDE for one vehicle: the 18 channel values (us PWM; ArduPilot's
    0 / 65535 semantics apply, see docs/protocols.md)."""

    t: float
    vehicle: str
    channels: tuple[int, ...]

    def __init__(self, t: float, vehicle: str, channels: tuple[int, ...]) -> None:
        d = self.__dict__
        d["t"] = t
        d["vehicle"] = vehicle
        d["channels"] = channels
