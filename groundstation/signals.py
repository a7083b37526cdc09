"""The frozen records that flow along the loop's arrows (see docs/architecture.md).

World frame z up (the papers' e3), SI units; vehicle arrays are indexed 0 for uav1, 1 for
uav2. Every record carries `t`, the loop clock's time in seconds.

They are built several times a tick, so `direct_init` gives each an `__init__` that stores
its fields straight into the instance (the generated one of a frozen dataclass goes through
`object.__setattr__` per field, twice as slow).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

__all__ = [
    "RC_CHANNEL_COUNT",
    "ControlOutput",
    "RcCommand",
    "Setpoint",
    "SystemState",
    "direct_init",
]

RC_CHANNEL_COUNT = 18

_Record = TypeVar("_Record", bound=type)


def direct_init(cls: _Record) -> _Record:
    """A frozen dataclass with the same `__init__` (its fields in order, their defaults) that
    writes the fields into the instance's `__dict__` directly; generated as `dataclasses`
    generates its own. Frozen stays frozen: only assignment after `__init__` is refused."""
    fields = dataclasses.fields(cls)
    defaults = {}
    params = []
    for f in fields:
        if f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: direct_init takes no default_factory")
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            defaults[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
    lines = [f"def __init__(self, {', '.join(params)}):", "    d = self.__dict__"]
    lines += [f"    d[{f.name!r}] = {f.name}" for f in fields]
    namespace: dict = {}
    exec("\n".join(lines), defaults, namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = f"The {cls.__name__} of these fields."
    cls.__init__ = init  # type: ignore[misc]
    return cls


@direct_init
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


@direct_init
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


@direct_init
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


@direct_init
@dataclass(frozen=True)
class RcCommand:
    """One RC_CHANNELS_OVERRIDE for one vehicle: the 18 channel values (us PWM; ArduPilot's
    0 / 65535 semantics apply, see docs/protocols.md)."""

    t: float
    vehicle: str
    channels: tuple[int, ...]
