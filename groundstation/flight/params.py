"""The vehicles' ArduCopter parameters: read over MAVLink, checked against the config, saved.

The force -> PWM map (groundstation/control/actuation.py) inverts STABILIZE with the
parameters the config describes (`vehicles[k]`: MOT_THST_HOVER, RCx_*, ANGLE_MAX), and the
flight's failsafes rest on others (RC_OVERRIDE_TIME, FS_THR_*, SYSID_MYGCS). None of them is
assumed: `read_params` asks each vehicle (PARAM_REQUEST_READ, or PARAM_REQUEST_LIST for all),
`check_params` compares with the config and the rules below, one line per mismatch naming the
config's value and the vehicle's. docs/mavlink.md, "Parameters", says where each comes from
in the firmware. `set_params` makes a vehicle match its config (PARAM_SET, each value read
back from the firmware's answer): ``groundstation params --apply``.

Renamed on ArduPilot's master branch, read under either name: ANGLE_MAX (centidegrees) ->
ATC_ANGLE_MAX (degrees), SYSID_MYGCS -> MAV_GCS_SYSID.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from groundstation.config import Config
from groundstation.flight.arming import ARMING_DELAY
from groundstation.flight.ends import call_quietly, open_links
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.flight.param_io import (
    RENAMED,
    format_param_file,
    read_all_params,
    read_param_file,
    read_params,
    set_params,
)
from sitl.config import VehicleConfig
from sitl.model.arducopter_params import FIRMWARE_DEFAULTS, config_params

__all__ = [
    "BATTERY_PARAMS",
    "FAILSAFE_ACTIONS",
    "RENAMED",
    "ParamChange",
    "ParamFinding",
    "check_params",
    "checked_names",
    "config_overrides",
    "config_values",
    "expected_params",
    "failsafe_summary",
    "format_param_file",
    "pair_findings",
    "planned_changes",
    "read_all_params",
    "read_param_file",
    "read_params",
    "set_params",
]

FORCE_MAP = "changes the force map"
FAILSAFE = "changes the failsafes"
# Parameters the force map assumes at the firmware default when the config has no key for
# them (thrust_max was measured with them); preflight.params may name other values.
_ASSUMED = ("MOT_THST_EXPO", "MOT_SPIN_MIN", "MOT_SPIN_MAX")
# Differences only warned about: the yaw stick stays at trim, and the rest changes no command.
_INFO = ("PILOT_Y_RATE", "RC_FS_TIMEOUT", "ARMING_CHECK", "MOT_SPOOL_TIME")
_TOLERANCE = {"MOT_THST_HOVER": 0.005, "ANGLE_MAX": 0.5}


def checked_names(vehicle: VehicleConfig) -> list[str]:
    """Every parameter `check_params` reads for one vehicle (old names; see RENAMED)."""
    rc = vehicle.rc
    names = ["MOT_THST_HOVER", "MOT_THST_EXPO", "MOT_SPIN_MIN", "MOT_SPIN_MAX"]
    names += ["RCMAP_ROLL", "RCMAP_PITCH", "RCMAP_THROTTLE", "RCMAP_YAW"]
    for ch in (rc.roll, rc.pitch, rc.throttle, rc.yaw):
        n = ch.channel
        names += [f"RC{n}_MIN", f"RC{n}_TRIM", f"RC{n}_MAX", f"RC{n}_DZ", f"RC{n}_REVERSED"]
    names += ["ANGLE_MAX", "ATC_ANGLE_BOOST", "SIMPLE", "SUPER_SIMPLE", "SYSID_MYGCS"]
    names += ["RC_OVERRIDE_TIME"]
    names += ["FS_THR_ENABLE", "FS_THR_VALUE", "DISARM_DELAY", *_INFO]
    names += ["FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS", "LAND_SPEED", *BATTERY_PARAMS]
    return names


BATTERY_PARAMS = (
    "BATT_MONITOR",
    "BATT_LOW_VOLT",
    "BATT_LOW_TIMER",
    "BATT_CRT_VOLT",
    "BATT_FS_LOW_ACT",
    "BATT_FS_CRT_ACT",
    "BATT_FS_VOLTSRC",
)
"""The battery failsafe's parameters (libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp): the
supervisor judges each vehicle's SYS_STATUS voltage with them (sitl.model.battery_monitor)."""
# Copter's failsafe actions (Copter.h FailsafeAction), as the pre-flight lines name them;
# without a position estimate every RTL-like action ends in LAND with its 4 s pause.
FAILSAFE_ACTIONS = {
    0: "nothing",
    1: "LAND (4 s pause)",
    2: "RTL -> LAND (no position; 4 s pause)",
    3: "SmartRTL -> RTL -> LAND (4 s pause)",
    4: "SmartRTL -> LAND (4 s pause)",
    5: "disarm (terminate)",
    6: "DO_LAND_START -> RTL -> LAND (4 s pause)",
    7: "brake -> LAND (4 s pause)",
}
# FS_GCS_ENABLE value -> FailsafeAction (ArduCopter/events.cpp failsafe_gcs_on_event)
_GCS_ACTIONS = {1: 2, 2: 2, 3: 3, 4: 4, 5: 1, 6: 6, 7: 7}


def expected_params(config: Config, k: int) -> dict[str, float]:
    """What vehicle k's parameters must be for this config: the config's own keys
    (vehicles[k] -> MOT_THST_HOVER, RCMAP_*, RCx_*, ANGLE_MAX, PILOT_Y_RATE, with
    ATC_ANGLE_BOOST 1 and SIMPLE 0 as the force map assumes; gcs.sysid -> SYSID_MYGCS), the
    firmware defaults for the force-map parameters the config has no key for, then
    `preflight.params`."""
    v = config.vehicles[k]
    out = {n: float(FIRMWARE_DEFAULTS[n]) for n in _ASSUMED + _INFO if n in FIRMWARE_DEFAULTS}
    out.update({n: float(x) for n, x in config_params(v).items()})
    out["SYSID_MYGCS"] = float(config.gcs.sysid)
    out.update({n: float(x) for n, x in config.preflight.params.items()})
    return out


@dataclass(frozen=True)
class ParamFinding:
    """One pre-flight parameter line: `passed` False fails the pre-flight check."""

    vehicle: str
    name: str
    passed: bool
    detail: str


def _fmt(x: float | None) -> str:
    if x is None:
        return "missing"
    return f"{x:g}" if abs(x - round(x)) > 1e-6 else f"{round(x)}"


def _value(values: Mapping[str, float], name: str) -> float | None:
    """A parameter under its old name, else under master's (ATC_ANGLE_MAX deg -> cdeg)."""
    if name in values:
        return float(values[name])
    new = RENAMED.get(name)
    if new is not None and new in values:
        return float(values[new]) * (100.0 if name == "ANGLE_MAX" else 1.0)
    return None


def _differs(name: str, a: float, b: float) -> bool:
    tol = _TOLERANCE.get(name, 1e-4 * max(1.0, abs(b)))
    return abs(a - b) > tol


def check_params(config: Config, k: int, values: Mapping[str, float]) -> list[ParamFinding]:
    """Vehicle k's parameters against the config: one finding per mismatch or missing value
    (config value and vehicle value in the line), and the failsafe rules:

    - RC_OVERRIDE_TIME > 0: 0 ignores every override, < 0 never times one out
      (libraries/RC_Channel/RC_Channel.cpp ``RC_Channel::has_override``).
    - FS_THR_ENABLE != 0: with no receiver it is the only thing that lands a vehicle whose
      overrides stop (ArduCopter/radio.cpp ``read_radio``).
    - 910 <= FS_THR_VALUE < RCx_MIN - 10 of the throttle (the lowest throttle we send): the
      firmware's own pre-arm rule (ArduCopter/AP_Arming_Copter.cpp ``parameter_checks``,
      "Check FS_THR_VALUE"); a throttle below it is a radio failsafe (radio.cpp
      ``set_throttle_and_failsafe``).
    - DISARM_DELAY 0 or longer than the arming delay plus 1 s: the vehicle sits at throttle
      minimum that long after arming (ArduCopter/motors.cpp ``auto_disarm_check``).
    - BATT_MONITOR != 0, BATT_LOW_VOLT > 0, BATT_LOW_TIMER > 0: the battery failsafe is on
      (AP_BattMonitor_Backend::update_failsafes; the supervisor judges SYS_STATUS with the
      same parameters).
    RC_FS_TIMEOUT, ARMING_CHECK, MOT_SPOOL_TIME differing from the defaults are warnings, and
    so are an FS_GCS_ENABLE that is not an action, an FS_GCS_TIMEOUT below the firmware's 2 s
    when the GCS failsafe is on, and BATT_FS_VOLTSRC 1 (the sag-compensated voltage: the
    supervisor only sees the raw one).
    """
    v = config.vehicles[k]
    expected = expected_params(config, k)
    out: list[ParamFinding] = []

    def add(name: str, ok: bool, text: str, why: str) -> None:
        out.append(ParamFinding(v.name, name, ok, f"{text} ({why})"))

    for name, want in expected.items():
        got = _value(values, name)
        why = "warning" if name in _INFO else FAILSAFE if name == "SYSID_MYGCS" else FORCE_MAP
        if got is None:
            add(name, name in _INFO, f"{name}: config {_fmt(want)}, vehicle missing", why)
        elif _differs(name, got, want):
            add(name, name in _INFO, f"{name}: config {_fmt(want)}, vehicle {_fmt(got)}", why)
    thr_min = float(v.rc.throttle.min)
    rules: list[tuple[str, Callable[[float], bool], str]] = [
        ("RC_OVERRIDE_TIME", lambda x: x > 0, "need > 0"),
        ("FS_THR_ENABLE", lambda x: x != 0, "need the radio failsafe on (1)"),
        (
            "FS_THR_VALUE",
            lambda x: 910 <= x < thr_min - 10,
            f"need 910 .. RC{v.rc.throttle.channel}_MIN - 10 ({thr_min - 10:g})",
        ),
        ("DISARM_DELAY", lambda x: x == 0 or x > ARMING_DELAY + 1.0, "need 0 or > 3 s"),
        ("BATT_MONITOR", lambda x: x != 0, "need a battery monitor (the battery failsafe)"),
        ("BATT_LOW_VOLT", lambda x: x > 0, "need > 0: the battery failsafe's threshold"),
        ("BATT_LOW_TIMER", lambda x: x > 0, "need > 0: 0 turns the battery failsafe off"),
    ]
    warnings: list[tuple[str, Callable[[float], bool], str]] = [
        ("FS_GCS_ENABLE", lambda x: x in FAILSAFE_ACTIONS, "not an action (the firmware: RTL)"),
        ("BATT_FS_VOLTSRC", lambda x: x == 0, "the supervisor judges the raw voltage"),
    ]
    if _value(values, "FS_GCS_ENABLE"):
        need = "need >= 2 s, the firmware's range (GCS seen: our HEARTBEAT or RC override)"
        warnings.append(("FS_GCS_TIMEOUT", lambda x: x >= 2, need))
    checks = [(*r, False) for r in rules] + [(*w, True) for w in warnings]
    for name, rule, need, warn in checks:
        got = _value(values, name)
        why = "warning" if warn else FAILSAFE
        if got is None:
            add(name, warn, f"{name}: vehicle missing", why)
        elif not rule(got):
            add(name, warn, f"{name}: vehicle {_fmt(got)}, {need}", why)
    return out


def pair_findings(config: Config, values: Sequence[Mapping[str, float]]) -> list[ParamFinding]:
    """What must agree between the vehicles: LAND_SPEED (within 1 cm/s): when the pair
    lands, both descend in the firmware's LAND at their own LAND_SPEED, and a difference
    tilts the bar by that much a second."""
    speeds = [_value(v, "LAND_SPEED") for v in values]
    known = [x for x in speeds if x is not None]
    if len(known) < 2 or max(known) - min(known) <= 1.0:
        return []
    listed = ", ".join(f"{v.name} {_fmt(x)}" for v, x in zip(config.vehicles, speeds, strict=False))
    return [
        ParamFinding(
            "pair",
            "LAND_SPEED",
            False,
            f"LAND_SPEED: {listed} cm/s (the pair lands at one speed: the bar would tilt)",
        )
    ]


def failsafe_summary(values: Mapping[str, float]) -> tuple[str, str]:
    """A vehicle's own failsafes in words for the pre-flight lines: (GCS failsafe,
    battery failsafe), from its parameters (firmware defaults where it did not report)."""
    get = {**FIRMWARE_DEFAULTS, **values}.get
    gcs = int(get("FS_GCS_ENABLE", 0))
    if gcs == 0:
        gcs_text = "off (FS_GCS_ENABLE 0)"
    else:
        action = FAILSAFE_ACTIONS.get(_GCS_ACTIONS.get(gcs, 2), "RTL")
        gcs_text = (
            f"{action} {get('FS_GCS_TIMEOUT', 5.0):g} s after our last HEARTBEAT or RC "
            f"override (FS_GCS_ENABLE {gcs})"
        )
    low, timer = float(get("BATT_LOW_VOLT", 0.0)), float(get("BATT_LOW_TIMER", 0.0))
    act = int(get("BATT_FS_LOW_ACT", 0))
    battery_text = (
        f"below BATT_LOW_VOLT {low:g} V for > {timer:g} s: the pair lands; the vehicle "
        f"itself: {FAILSAFE_ACTIONS.get(act, str(act))} (BATT_FS_LOW_ACT {act})"
    )
    crt = float(get("BATT_CRT_VOLT", 0.0))
    if crt > 0:
        crt_act = int(get("BATT_FS_CRT_ACT", 0))
        battery_text += f"; below BATT_CRT_VOLT {crt:g} V: {FAILSAFE_ACTIONS.get(crt_act, crt_act)}"
    return gcs_text, battery_text


def config_overrides(values: Mapping[str, float], k: int) -> list[str]:
    """``--set`` overrides that make `vehicles[k]` of a config describe a vehicle with these
    parameters (hover throttle, lean limit, RC map and ranges): a config from the vehicle."""
    out: list[str] = []
    if "MOT_THST_HOVER" in values:
        out.append(f"vehicles.{k}.hover_throttle={values['MOT_THST_HOVER']:.4g}")
    cdeg = _value(values, "ANGLE_MAX")
    if cdeg is not None:
        out.append(f"vehicles.{k}.angle_max={math.radians(cdeg / 100.0):.6g}")
    if "PILOT_Y_RATE" in values:
        out.append(f"vehicles.{k}.pilot_yaw_rate={math.radians(values['PILOT_Y_RATE']):.6g}")
    for stick in ("roll", "pitch", "throttle", "yaw"):
        n = values.get(f"RCMAP_{stick.upper()}")
        if n is None:
            continue
        n = int(n)
        out.append(f"vehicles.{k}.rc.{stick}.channel={n}")
        for key, field in (("MIN", "min"), ("TRIM", "trim"), ("MAX", "max"), ("DZ", "dead_zone")):
            if f"RC{n}_{key}" in values:
                out.append(f"vehicles.{k}.rc.{stick}.{field}={int(values[f'RC{n}_{key}'])}")
        if f"RC{n}_REVERSED" in values:
            rev = "true" if values[f"RC{n}_REVERSED"] else "false"
            out.append(f"vehicles.{k}.rc.{stick}.reversed={rev}")
    return out


def config_values(
    config: Config, k: int, vehicle: Mapping[str, float] | None = None
) -> dict[str, float]:
    """`expected_params` of vehicle k under the names the vehicle uses: master's name
    (RENAMED; ATC_ANGLE_MAX in degrees) where `vehicle`'s values have only that one."""
    have = vehicle or {}
    out: dict[str, float] = {}
    for name, x in expected_params(config, k).items():
        new = RENAMED.get(name)
        if new is not None and name not in have and new in have:
            out[new] = x / 100.0 if name == "ANGLE_MAX" else x
        else:
            out[name] = x
    return out


@dataclass(frozen=True)
class ParamChange:
    """One parameter `--apply` sets on a vehicle, under the vehicle's name and in its units:
    its value before, the config's, and what the firmware stored (None: not answered)."""

    vehicle: str
    name: str
    before: float
    wanted: float
    after: float | None = None

    def line(self) -> str:
        """``MOT_THST_HOVER 0.39 -> 0.5``."""
        return f"{self.name} {_fmt(self.before)} -> {_fmt(self.wanted)}"

    def result(self) -> str:
        """`line` with what the firmware made of it when it rounded or clamped the value, or
        did not answer."""
        text = self.line()
        if self.after is None:
            return f"{text}: no answer (not set?)"
        if self.after != self.wanted and _differs(self.name, self.after, self.wanted):
            return f"{text}: the firmware stored {_fmt(self.after)}"
        return text


def planned_changes(config: Config, k: int, values: Mapping[str, float]) -> list[ParamChange]:
    """What `--apply` sets on vehicle k: each of the config's values (`config_values`) that
    the vehicle has and that differs from it as `check_params` compares them."""
    name_of = {n: n for n in values}
    for old, new in RENAMED.items():
        if new in values and old not in values:
            name_of[old] = new
    out: list[ParamChange] = []
    for name, want in expected_params(config, k).items():
        got = _value(values, name)
        if got is None or not _differs(name, got, want):
            continue
        on_vehicle = name_of[name]
        scale = 0.01 if on_vehicle != name and name == "ANGLE_MAX" else 1.0
        out.append(
            ParamChange(config.vehicles[k].name, on_vehicle, values[on_vehicle], want * scale)
        )
    return out


# --- `groundstation params` -----------------------------------------------------------------


def format_param_table(
    config: Config, k: int, values: Mapping[str, float], names: Sequence[str] | None = None
) -> str:
    """Vehicle k's parameters beside the config's value and the firmware default; the last
    column marks a difference from the config (``!``) or from the default (``*``)."""
    expected = expected_params(config, k)
    rows = [f"{'NAME':16s} {'VEHICLE':>10s} {'CONFIG':>10s} {'DEFAULT':>10s}"]
    for name in names if names is not None else sorted(values):
        got = _value(values, name)
        want = expected.get(name)
        default = FIRMWARE_DEFAULTS.get(name)
        mark = ""
        if got is not None and want is not None and _differs(name, got, want):
            mark = "! config"
        elif got is not None and default is not None and _differs(name, got, default):
            mark = "* default"
        cells = [
            _fmt(got),
            "" if want is None else _fmt(want),
            "" if default is None else _fmt(default),
        ]
        rows.append(f"{name:16s} {cells[0]:>10s} {cells[1]:>10s} {cells[2]:>10s}  {mark}".rstrip())
    return "\n".join(rows)


def _changed_overrides(
    values: Mapping[str, float], expected: Mapping[str, float], k: int
) -> list[str]:
    """`config_overrides` of the vehicle's values, less those the config already has."""
    have = dict(o.split("=", 1) for o in config_overrides(expected, k))

    def same(a: str, b: str | None) -> bool:
        if b is None:
            return False
        try:
            return math.isclose(float(a), float(b), rel_tol=1e-3)
        except ValueError:
            return a == b

    return [
        o
        for o in config_overrides(values, k)
        if not same(o.split("=", 1)[1], have.get(o.split("=", 1)[0]))
    ]


def run_params_command(
    config: Config,
    vehicles: Sequence[str] = (),
    pull_all: bool = False,
    write: Path | None = None,
    timeout: float | None = None,
    echo: Callable[[str], None] = print,
    apply: bool = False,
    yes: bool = False,
    confirm: Callable[[str], bool] | None = None,
) -> int:
    """`groundstation params`: pull each vehicle's parameters (the checked ones, or all),
    show them against the config and the firmware defaults, print the pre-flight findings
    and the ``--set`` overrides that make the config describe the vehicle, and optionally
    write ``<write>/<name>.param`` (the vehicle's values, a backup) and
    ``<write>/<name>.config.param`` (the config's). `apply`: then set the config's values on
    the vehicles (`apply_config`). Exit 0 all as the config, 1 a mismatch fails the
    pre-flight check (or `apply` was refused), 2 a vehicle did not answer."""
    ks = [k for k, v in enumerate(config.vehicles) if not vehicles or v.name in vehicles]
    wait = timeout if timeout is not None else config.preflight.param_timeout
    links = open_links(config, time.monotonic)
    chosen = [links[k] for k in ks]
    try:
        for link in chosen:
            if not link.wait_heartbeat(timeout=10.0):
                echo(f"{link.name}: no heartbeat in 10 s")
                return 2
        if pull_all:
            got = read_all_params(chosen, timeout=max(wait, 30.0))
        else:
            got = read_params(chosen, [checked_names(config.vehicles[k]) for k in ks], wait)
        code = _report(config, ks, got, pull_all, write, wait, echo)
        if apply and code != 2:
            code = apply_config(config, ks, chosen, got, yes, confirm, echo, wait)
    finally:
        for link in links:
            call_quietly(link.close)
    return code


def _report(
    config: Config,
    ks: Sequence[int],
    got: Sequence[Mapping[str, float]],
    pull_all: bool,
    write: Path | None,
    wait: float,
    echo: Callable[[str], None],
) -> int:
    """The table, findings and overrides of each vehicle, the files; the exit code."""
    code = 0
    for k, values in zip(ks, got, strict=True):
        v = config.vehicles[k]
        if not values:
            echo(f"{v.name} (sysid {v.sysid}): no parameters in {wait:g} s")
            code = 2
            continue
        echo(f"{v.name} (sysid {v.sysid}): {len(values)} parameters")
        names = sorted(values) if pull_all else checked_names(v)
        echo(format_param_table(config, k, values, names))
        for f in check_params(config, k, values):
            echo(f"{'WARN' if f.passed else 'FAIL'}  {f.detail}")
            code = max(code, 0 if f.passed else 1)
        gcs, battery = failsafe_summary(values)
        echo(f"gcs failsafe: {gcs}")
        echo(f"battery failsafe: {battery}")
        made = _changed_overrides(values, expected_params(config, k), k)
        if made:
            echo(f"config from {v.name}: " + " ".join(f"--set {o}" for o in made))
        if write is not None:
            write.mkdir(parents=True, exist_ok=True)
            path = write / f"{v.name}.param"
            path.write_text(format_param_file(values, header=f"{v.name} (sysid {v.sysid})"))
            echo(f"wrote {path} (the vehicle's values)")
            mine = write / f"{v.name}.config.param"
            source = config.source_path or "the config"
            where = f"{v.name} (sysid {v.sysid}): the values of {source}"
            mine.write_text(format_param_file(config_values(config, k, values), header=where))
            echo(f"wrote {mine} (the config's values)")
    if len(ks) == len(config.vehicles):
        for f in pair_findings(config, got):
            echo(f"FAIL  {f.detail}")
            code = max(code, 1)
    return code


def apply_config(
    config: Config,
    ks: Sequence[int],
    links: Sequence[MavlinkVehicleLink],
    values: Sequence[Mapping[str, float]],
    yes: bool = False,
    confirm: Callable[[str], bool] | None = None,
    echo: Callable[[str], None] = print,
    timeout: float = 5.0,
) -> int:
    """``groundstation params --apply``: the config's values (`planned_changes`) set on
    vehicles `ks` (`links`, whose parameters were read as `values`) after a confirmation
    (`yes` skips it), never on an armed vehicle; prints each change as the firmware stored
    it, then the pre-flight findings again. Exit 0 every vehicle now as the config, 1
    refused or a mismatch remains, 2 a vehicle did not answer a PARAM_SET."""
    plans = [planned_changes(config, k, x) for k, x in zip(ks, values, strict=True)]
    for link, plan in zip(links, plans, strict=True):
        echo(f"{link.name}: {len(plan) or 'no'} parameter(s) to set")
        for change in plan:
            echo(f"  {change.line()}")
    if not any(plans):
        return 0
    armed = [link.name for link in links if link.health().armed]
    if armed:
        echo(f"refused: {', '.join(armed)} armed (parameters are set on the ground, disarmed)")
        return 1
    if not yes:
        ask = confirm or (lambda q: input(q).strip().lower() in ("y", "yes"))
        if not ask(f"set {sum(map(len, plans))} parameter(s) as the config says? [y/N] "):
            echo("nothing set")
            return 1
    stored = set_params(links, [{c.name: c.wanted for c in plan} for plan in plans], timeout)
    code = 0
    for k, link, plan, answer, before in zip(ks, links, plans, stored, values, strict=True):
        done = [replace(c, after=answer.get(c.name)) for c in plan]
        for change in done:
            echo(f"{link.name}: set {change.result()}")
        if any(c.after is None for c in done):
            code = 2
        now = {**before, **answer}
        for f in check_params(config, k, now):
            echo(f"{link.name}: {'WARN' if f.passed else 'FAIL'}  {f.detail}")
            code = max(code, 0 if f.passed else 1)
    return code
