"""ArduCopter's parameters as the simulated firmware has them: names, firmware defaults, units.

One table both ends import: the simulated vehicles (sitl/wire/mavlink_vehicle.py serves it on
the MAVLink parameter protocol, the worlds read their truth from it) and the ground station
(its ``params`` command and pre-flight check compare a vehicle's values with its config).

Defaults are ArduCopter 4.5's (read, not copied, from ``ArduCopter/Parameters.cpp``,
``ArduCopter/config.h``, ``ArduCopter/radio.cpp`` ``default_dead_zones``,
``libraries/AP_Motors/AP_MotorsMulticopter.cpp`` and ``AP_Motors_Class.cpp`` var_info,
``libraries/RC_Channel/RC_Channel.cpp`` / ``RC_Channels_VarInfo.h``,
``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``,
``libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp``). Names and units are the firmware's
own: ``ANGLE_MAX`` in centidegrees, ``LAND_SPEED`` in cm/s, PWM in us (ArduPilot master
renames some of them, e.g. ``ATC_ANGLE_MAX`` in degrees and ``MAV_GCS_SYSID``; this table is
the 4.5 stable release's).

`FIRMWARE_DEFAULTS` holds every parameter the simulated vehicle serves; `vehicle_params`
turns a table into the STABILIZE model's `ArduCopterParams`; `config_params` gives the values
a ground-station vehicle entry assumes (what a pre-flight check compares with the vehicle's).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from types import MappingProxyType
from typing import Protocol

from sitl.model.arducopter import ArduCopterParams, RcChannelMap

__all__ = [
    "FIRMWARE_DEFAULTS",
    "FORCE_MAP_PARAMS",
    "PARAM_TYPES",
    "PARAM_UNITS",
    "RC_CHANNELS_SERVED",
    "ParamError",
    "air_density_ratio",
    "config_params",
    "density_compensation_gain",
    "params_with",
    "stored_value",
    "vehicle_params",
]

RC_CHANNELS_SERVED = 8
"""RC1_* .. RC8_* are served (the firmware has 16; the rest are never used here)."""

# name -> (firmware default, unit, MAV_PARAM_TYPE name)
_TABLE: dict[str, tuple[float, str, str]] = {
    # AP_MotorsMulticopter var_info
    "MOT_THST_HOVER": (0.35, "", "REAL32"),
    "MOT_THST_EXPO": (0.65, "", "REAL32"),
    "MOT_SPIN_ARM": (0.10, "", "REAL32"),
    "MOT_SPIN_MIN": (0.15, "", "REAL32"),
    "MOT_SPIN_MAX": (0.95, "", "REAL32"),
    "MOT_SPOOL_TIME": (0.5, "s", "REAL32"),
    "MOT_SPOOL_TIM_DN": (0.0, "s", "REAL32"),
    "MOT_HOVER_LEARN": (2.0, "", "INT8"),
    "MOT_BAT_VOLT_MAX": (0.0, "V", "REAL32"),
    "MOT_BAT_VOLT_MIN": (0.0, "V", "REAL32"),
    "MOT_PWM_MIN": (0.0, "PWM", "INT16"),
    "MOT_PWM_MAX": (0.0, "PWM", "INT16"),
    # AP_RCMapper
    "RCMAP_ROLL": (1.0, "", "INT8"),
    "RCMAP_PITCH": (2.0, "", "INT8"),
    "RCMAP_THROTTLE": (3.0, "", "INT8"),
    "RCMAP_YAW": (4.0, "", "INT8"),
    # RC_Channels_VarInfo.h
    "RC_OVERRIDE_TIME": (3.0, "s", "REAL32"),
    "RC_FS_TIMEOUT": (1.0, "s", "REAL32"),
    "RC_OPTIONS": (32.0, "", "INT32"),  # ArduCopter: ARMING_CHECK_THROTTLE
    # ArduCopter/Parameters.cpp
    "FS_THR_ENABLE": (1.0, "", "INT8"),
    "FS_THR_VALUE": (975.0, "PWM", "INT16"),
    "FS_OPTIONS": (0.0, "", "INT32"),
    "FS_GCS_ENABLE": (0.0, "", "INT8"),
    "FS_GCS_TIMEOUT": (5.0, "s", "REAL32"),
    "ANGLE_MAX": (3000.0, "cdeg", "INT16"),
    "PILOT_Y_RATE": (202.5, "deg/s", "REAL32"),
    "PILOT_Y_EXPO": (0.0, "", "REAL32"),
    "PILOT_THR_BHV": (0.0, "", "INT16"),
    "THR_DZ": (100.0, "PWM", "INT16"),
    "SYSID_THISMAV": (1.0, "", "INT16"),
    "SYSID_MYGCS": (255.0, "", "INT16"),
    "SIMPLE": (0.0, "", "INT8"),
    "SUPER_SIMPLE": (0.0, "", "INT8"),
    "ARMING_CHECK": (1.0, "", "INT32"),
    "DISARM_DELAY": (10.0, "s", "INT8"),
    "LAND_SPEED": (50.0, "cm/s", "INT16"),
    "LAND_SPEED_HIGH": (0.0, "cm/s", "INT16"),
    "LAND_ALT_LOW": (1000.0, "cm", "INT16"),
    "LAND_REPOSITION": (1.0, "", "INT8"),
    "WPNAV_SPEED_DN": (150.0, "cm/s", "REAL32"),
    "WPNAV_ACCEL_Z": (100.0, "cm/s/s", "REAL32"),
    "PSC_JERK_Z": (5.0, "m/s/s/s", "REAL32"),
    "FRAME_CLASS": (1.0, "", "INT8"),
    "FRAME_TYPE": (1.0, "", "INT8"),
    # AC_AttitudeControl var_info
    "ATC_ANGLE_BOOST": (1.0, "", "INT8"),
    # AP_BattMonitor_Params var_info (BATT_MONITOR: HAL_BATT_MONITOR_DEFAULT of the Pixhawk
    # boards and of SITL, analog voltage and current; the generic default is 0, none)
    "BATT_MONITOR": (4.0, "", "INT8"),
    "BATT_LOW_VOLT": (10.5, "V", "REAL32"),
    "BATT_LOW_TIMER": (10.0, "s", "INT8"),
    "BATT_CRT_VOLT": (0.0, "V", "REAL32"),
    "BATT_FS_LOW_ACT": (0.0, "", "INT8"),
    "BATT_FS_CRT_ACT": (0.0, "", "INT8"),
    "BATT_FS_VOLTSRC": (0.0, "", "INT8"),
    "BATT_ARM_VOLT": (0.0, "V", "REAL32"),
}
# RC_Channel.cpp var_info (1100/1500/1900, not reversed); dead zones as radio.cpp
# default_dead_zones sets them on the default RCMAP channels (20 roll/pitch/yaw, 30 throttle).
for _n in range(1, RC_CHANNELS_SERVED + 1):
    _TABLE[f"RC{_n}_MIN"] = (1100.0, "PWM", "INT16")
    _TABLE[f"RC{_n}_TRIM"] = (1500.0, "PWM", "INT16")
    _TABLE[f"RC{_n}_MAX"] = (1900.0, "PWM", "INT16")
    _TABLE[f"RC{_n}_REVERSED"] = (0.0, "", "INT8")
    _TABLE[f"RC{_n}_DZ"] = ({1: 20.0, 2: 20.0, 3: 30.0, 4: 20.0}.get(_n, 0.0), "PWM", "INT16")
    _TABLE[f"RC{_n}_OPTION"] = (0.0, "", "INT16")

FIRMWARE_DEFAULTS: Mapping[str, float] = MappingProxyType({k: v[0] for k, v in _TABLE.items()})
"""Every served parameter's ArduCopter default (firmware units)."""
PARAM_UNITS: Mapping[str, str] = MappingProxyType({k: v[1] for k, v in _TABLE.items()})
"""Firmware units ("" for none): PWM us, cdeg, s, cm/s, cm, deg/s, V."""
PARAM_TYPES: Mapping[str, str] = MappingProxyType({k: v[2] for k, v in _TABLE.items()})
"""MAV_PARAM_TYPE name (without the prefix) each parameter is stored as."""

FORCE_MAP_PARAMS: tuple[str, ...] = (
    "MOT_THST_HOVER",
    "MOT_THST_EXPO",
    "MOT_SPIN_MIN",
    "MOT_SPIN_MAX",
    "ANGLE_MAX",
    "ATC_ANGLE_BOOST",
    "PILOT_Y_RATE",
    "RCMAP_ROLL",
    "RCMAP_PITCH",
    "RCMAP_THROTTLE",
    "RCMAP_YAW",
    "SIMPLE",
    "SUPER_SIMPLE",
    *(f"RC{n}_{f}" for n in range(1, 5) for f in ("MIN", "TRIM", "MAX", "DZ", "REVERSED")),
)
"""The parameters the force -> PWM map (docs/actuation.md) depends on, RC1-4 for the
default RCMAP (a remapped vehicle also needs its mapped channels' RCn_*)."""

_INT_TYPES = ("INT8", "INT16", "INT32")
_INT_RANGE = {"INT8": (-128, 127), "INT16": (-32768, 32767), "INT32": (-(2**31), 2**31 - 1)}
_FLOAT32_MAX = 3.4028234663852886e38


class ParamError(ValueError):
    """A parameter value the firmware or the vehicle model rejects: `name` is the parameter,
    `reason` says why, quoting the value as it was given."""

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")
        self.name = name
        self.reason = reason


def stored_value(name: str, value: float) -> float:
    """`value` as the firmware stores parameter `name`: integer types rounded toward zero and
    clamped to their range (AP_Param::set_value casts the float), floats as float32 (beyond
    its range: infinite, as the C cast gives). An integer type needs a finite value."""
    kind = PARAM_TYPES[name]
    if kind in _INT_TYPES:
        lo, hi = _INT_RANGE[kind]
        return float(min(max(int(value), lo), hi))
    if abs(value) > _FLOAT32_MAX:
        return math.copysign(math.inf, value)
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


def params_with(overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """The firmware defaults with `overrides` applied (stored as the firmware stores them).

    Raises `ParamError` naming the parameter on an unknown name, a value that is not a
    number, not finite or beyond the range of the parameter's type (a config that clamps
    silently would not describe the vehicle).
    """
    table = dict(FIRMWARE_DEFAULTS)
    overrides = overrides or {}
    for name, value in overrides.items():
        if name not in table:
            raise ParamError(name, "not an ArduCopter parameter this vehicle has")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(name, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamError(name, f"must be finite, got {_given(table, overrides, name)}")
        kind = PARAM_TYPES[name]
        lo, hi = _INT_RANGE.get(kind, (-_FLOAT32_MAX, _FLOAT32_MAX))
        if not lo <= value <= hi:
            got = _given(table, overrides, name)
            raise ParamError(name, f"must fit its type {kind} ({lo:g}..{hi:g}), got {got}")
        table[name] = stored_value(name, value)
    return table


def _given(params: Mapping[str, float], written: Mapping[str, object], name: str) -> str:
    """Parameter `name` as it was given: its written value if any, else the table's (a
    whole number without the ".0" a config's float conversion added)."""
    value = written.get(name, params[name])
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
        return str(int(value))
    return repr(value)


def _channel(
    params: Mapping[str, float], stick: str, written: Mapping[str, object]
) -> RcChannelMap:
    """The channel map of `stick` (ROLL, PITCH, THROTTLE, YAW): RCMAP_<stick> picks the
    channel n, RCn_* its range; a `ParamError` names the parameter that breaks it."""
    key = f"RCMAP_{stick}"
    n = int(params[key])
    if not 1 <= n <= RC_CHANNELS_SERVED:
        why = f"channel must be one of 1..{RC_CHANNELS_SERVED}, got {_given(params, written, key)}"
        raise ParamError(key, why)
    names = {f: f"RC{n}_{f}" for f in ("MIN", "TRIM", "MAX", "DZ")}
    lo, trim, hi = (int(params[names[f]]) for f in ("MIN", "TRIM", "MAX"))
    if not lo < trim < hi:
        # the culprit: the one furthest from its firmware default (the others agree)
        bad = max(("MIN", "TRIM", "MAX"), key=lambda f: abs(params[names[f]] - _TABLE[names[f]][0]))
        got = " < ".join(_given(params, written, names[f]) for f in ("MIN", "TRIM", "MAX"))
        raise ParamError(names[bad], f"need RC{n}_MIN < RC{n}_TRIM < RC{n}_MAX, got {got}")
    dz = abs(int(params[names["DZ"]]))
    if trim + dz >= hi or trim - dz <= lo:
        why = f"{_given(params, written, names['DZ'])} us does not fit the range {lo}..{trim}..{hi}"
        raise ParamError(names["DZ"], why)
    return RcChannelMap(
        channel=n,
        min=lo,
        trim=trim,
        max=hi,
        reversed=params[f"RC{n}_REVERSED"] != 0,
        dead_zone=dz,
    )


def vehicle_params(
    params: Mapping[str, float], thrust_max: float, written: Mapping[str, object] | None = None
) -> ArduCopterParams:
    """The STABILIZE model's parameters (sitl/model/arducopter.py) of a parameter table.

    RCMAP_* pick the channels, RCn_* their ranges; ANGLE_MAX cdeg -> rad; MOT_THST_HOVER;
    PILOT_Y_RATE deg/s -> rad/s; ATC_ANGLE_BOOST. thrust_max: the true total thrust (N) at
    motor throttle 1 with a full battery. Raises `ParamError` naming the parameter on
    values the model rejects, quoting `written` (the values as a config gave them) where
    it has the parameter, else the table's.
    """
    written = written or {}
    sticks = ("ROLL", "PITCH", "THROTTLE", "YAW")
    maps = [_channel(params, s, written) for s in sticks]
    for k in range(1, 4):
        if maps[k].channel in [m.channel for m in maps[:k]]:
            key = f"RCMAP_{sticks[k]}"
            why = f"channel {_given(params, written, key)} is already another stick's"
            raise ParamError(key, why)
    angle = params["ANGLE_MAX"] / 100.0
    if not 10.0 <= angle <= 80.0:
        why = f"must be 1000..8000 cdeg (10..80 deg), got {_given(params, written, 'ANGLE_MAX')}"
        raise ParamError("ANGLE_MAX", why)
    hover = params["MOT_THST_HOVER"]
    if not 0.0 < hover < 1.0:
        why = f"must be in (0, 1), got {_given(params, written, 'MOT_THST_HOVER')}"
        raise ParamError("MOT_THST_HOVER", why)
    return ArduCopterParams(
        roll=maps[0],
        pitch=maps[1],
        throttle=maps[2],
        yaw=maps[3],
        angle_max=math.radians(angle),
        hover_throttle=hover,
        thrust_max=thrust_max,
        pilot_yaw_rate=math.radians(params["PILOT_Y_RATE"]),
        angle_boost=params["ATC_ANGLE_BOOST"] != 0,
        thrust_expo=params["MOT_THST_EXPO"],
    )


class _RcChannelLike(Protocol):
    @property
    def channel(self) -> int: ...
    @property
    def min(self) -> int: ...
    @property
    def trim(self) -> int: ...
    @property
    def max(self) -> int: ...
    @property
    def reversed(self) -> bool: ...
    @property
    def dead_zone(self) -> int: ...


class _RcMapLike(Protocol):
    @property
    def roll(self) -> _RcChannelLike: ...
    @property
    def pitch(self) -> _RcChannelLike: ...
    @property
    def throttle(self) -> _RcChannelLike: ...
    @property
    def yaw(self) -> _RcChannelLike: ...


class _VehicleLike(Protocol):
    """What `config_params` reads of a vehicle entry (sitl.config.VehicleConfig)."""

    @property
    def rc(self) -> _RcMapLike: ...
    @property
    def angle_max(self) -> float: ...
    @property
    def hover_throttle(self) -> float: ...
    @property
    def pilot_yaw_rate(self) -> float: ...


def config_params(vehicle: _VehicleLike) -> dict[str, float]:
    """The ArduCopter parameters a ground-station vehicle entry (`vehicles[k]`) assumes, in
    firmware units: MOT_THST_HOVER, ANGLE_MAX (cdeg, rounded), PILOT_Y_RATE (deg/s),
    ATC_ANGLE_BOOST 1, SIMPLE 0, SUPER_SIMPLE 0, RCMAP_* and each mapped channel's RCn_*.
    The inverse of `vehicle_params` (up to rounding), so a config whose sim sets exactly
    these flies the vehicle the config describes."""
    out: dict[str, float] = {
        "MOT_THST_HOVER": stored_value("MOT_THST_HOVER", vehicle.hover_throttle),
        "ANGLE_MAX": float(round(math.degrees(vehicle.angle_max) * 100.0)),
        "PILOT_Y_RATE": stored_value("PILOT_Y_RATE", math.degrees(vehicle.pilot_yaw_rate)),
        "ATC_ANGLE_BOOST": 1.0,
        "SIMPLE": 0.0,
        "SUPER_SIMPLE": 0.0,
    }
    for stick in ("roll", "pitch", "throttle", "yaw"):
        c = getattr(vehicle.rc, stick)
        out[f"RCMAP_{stick.upper()}"] = float(c.channel)
        out[f"RC{c.channel}_MIN"] = float(c.min)
        out[f"RC{c.channel}_TRIM"] = float(c.trim)
        out[f"RC{c.channel}_MAX"] = float(c.max)
        out[f"RC{c.channel}_REVERSED"] = 1.0 if c.reversed else 0.0
        out[f"RC{c.channel}_DZ"] = float(c.dead_zone)
    return out


def air_density_ratio(altitude: float) -> float:
    """ISA air density relative to sea level at `altitude` m AMSL (troposphere):
    (1 - 2.25577e-5 h)^4.2559. ArduPilot's AP_Baro::get_air_density_ratio gives the same
    from the barometer (1 / EAS2TAS^2); 0.971 at 300 m, 0.907 at 1000 m."""
    return (1.0 - 2.25577e-5 * altitude) ** 4.2559


def density_compensation_gain(ratio: float) -> float:
    """The factor the motors multiply the throttle by for air density
    (AP_MotorsMulticopter::get_compensation_gain, AP_MOTORS_DENSITY_COMP on by default):
    1 / clamp(ratio, 0.5, 1.25) when 0.3 < ratio < 1.5, else 1 (battery scaling, off with
    MOT_BAT_VOLT_MAX 0, not included)."""
    if 0.3 < ratio < 1.5:
        return 1.0 / min(max(ratio, 0.5), 1.25)
    return 1.0
