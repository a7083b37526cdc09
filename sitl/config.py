"""Typed YAML configs: frozen dataclasses filled from nested mappings, with validation.

A wrong, missing or out-of-range value raises `ConfigError` whose message is one line naming
the dotted key path and the reason, quoting the value as written
(``controller.gains.kp: expected 3 numbers, got 2: [1, 2]``).
Constraints ride on the dataclass fields' metadata: ``gt``, ``ge``, ``lt``, ``le``,
``choices``, ``length``. Both the simulator and the ground station use this loader; the
world's sections (``system``, ``vehicles``, ``sim``, ``mocap``) are defined here because the
simulator must read them without knowing the controller.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import yaml

from sitl.model.arducopter_params import ParamError, params_with, vehicle_params
from sitl.paths import default_config_path

__all__ = [
    "BatteryConfig",
    "ConfigError",
    "ElasticInitialConfig",
    "ElasticSimConfig",
    "MocapConfig",
    "PlausibilityConfig",
    "QualisysConfig",
    "RcChannelConfig",
    "RcMapConfig",
    "ReceiverConfig",
    "SimConfig",
    "SimMocapConfig",
    "SimVehicleConfig",
    "SystemConfig",
    "UdpMocapConfig",
    "UncertaintyConfig",
    "VehicleConfig",
    "WorldConfig",
    "apply_overrides",
    "from_mapping",
    "load_world_config",
    "load_yaml",
    "spec",
    "to_plain",
]


class ConfigError(ValueError):
    """A config value is wrong: the message names the key path and the reason."""


def spec(default: Any = dataclasses.MISSING, doc: str = "", **limits: Any) -> Any:
    """A dataclass field with a docstring and limits (gt, ge, lt, le, choices, length)."""
    meta = {"doc": doc, **limits}
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)  # type: ignore[misc]
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return field(default_factory=lambda d=default: d, metadata=meta)  # type: ignore[misc]
    return field(default=default, metadata=meta)


def _check_limits(value: Any, meta: Mapping[str, Any], path: str, written: Any = None) -> None:
    """`value` within the field's limits, else a ConfigError quoting `written` (the value as
    the config gave it, before conversion: an integer is not shown as a float)."""
    items = value if isinstance(value, tuple) else (value,)
    given = written if isinstance(written, list | tuple) else (written,)
    if len(given) != len(items):
        given = items
    for v, w in zip(items, given, strict=True):
        if isinstance(v, tuple):  # a nested tuple (e.g. 3-vectors): the same limits apply
            _check_limits(v, {k: meta[k] for k in ("gt", "ge", "lt", "le") if k in meta}, path, w)
            continue
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        shown = w if isinstance(w, int | float) and not isinstance(w, bool) else v
        if "gt" in meta and not v > meta["gt"]:
            raise ConfigError(f"{path}: must be > {meta['gt']}, got {shown}")
        if "ge" in meta and not v >= meta["ge"]:
            raise ConfigError(f"{path}: must be >= {meta['ge']}, got {shown}")
        if "lt" in meta and not v < meta["lt"]:
            raise ConfigError(f"{path}: must be < {meta['lt']}, got {shown}")
        if "le" in meta and not v <= meta["le"]:
            raise ConfigError(f"{path}: must be <= {meta['le']}, got {shown}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{path}: must be one of {list(meta['choices'])}, got {value!r}")


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, path)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return from_mapping(cast(type, tp), value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}.{i}") for i, v in enumerate(value))
        if len(value) != len(args):
            noun = "numbers" if all(a is float for a in args) else "items"
            raise ConfigError(f"{path}: expected {len(args)} {noun}, got {len(value)}: {value!r}")
        return tuple(
            _convert(a, v, f"{path}.{i}") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        vt = args[1] if args else Any
        return {str(k): _convert(vt, v, f"{path}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and _number_text(value):
            raise ConfigError(
                f"{path}: expected a number, got the text {value!r} (YAML reads an exponent "
                "as a number only with a point and a sign: 1.0e+3)"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp!r}")  # pragma: no cover


_EXPONENT_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _number_text(text: str) -> bool:
    """Whether `text` is a number in exponent notation that YAML 1.1 keeps as text (1e300,
    1.5e3: its floats need a point and a signed exponent)."""
    return _EXPONENT_TEXT.fullmatch(text.strip()) is not None


def from_mapping(cls: type, data: Any, path: str = "") -> Any:
    """Build the frozen dataclass `cls` from a mapping, validating every key."""
    where = path or "config"
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{_join(path, key)}: unknown key (known: {known})")
    kwargs = {}
    for name, f in fields.items():
        key_path = _join(path, name)
        if name in data:
            value = _convert(hints[name], data[name], key_path)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            raw = f.default_factory()
            value = _convert(hints[name], to_plain(raw), key_path)
        else:
            raise ConfigError(f"{key_path}: missing")
        if value is not None:
            _check_limits(value, f.metadata, key_path, data.get(name))
            if "length" in f.metadata and len(value) != f.metadata["length"]:
                raise ConfigError(
                    f"{key_path}: expected {f.metadata['length']} items, got {len(value)}: "
                    f"{data.get(name)!r}"
                )
        kwargs[name] = value
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(path)
    return obj


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def to_plain(obj: Any) -> Any:
    """A dataclass tree as plain dicts, lists and scalars (for YAML/JSON and the log)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply ``dotted.key=value`` overrides (value parsed as YAML) to a raw config mapping.

    List items are addressed by index (``vehicles.0.sysid=3``).
    """
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item}: expected dotted.key=value")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{key}: cannot parse value {text!r} ({exc})") from None
        node: Any = data
        parts = key.split(".")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            here = ".".join(parts[: i + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ConfigError(f"{here}: no such list item")
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    if node.get(part) is None:
                        node[part] = {}
                    node = node[part]
            else:
                raise ConfigError(f"{here}: cannot set a key inside a {type(node).__name__}")
    return data


def load_yaml(path: Path) -> dict:
    """Read a YAML mapping; a missing file or bad YAML is a ConfigError."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a YAML text file (not UTF-8 at byte {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})".replace("\n", " ")) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


# --- the world's sections -------------------------------------------------------------------


@dataclass(frozen=True)
class RcChannelConfig:
    """One RC input as ArduPilot maps it (RCx_MIN/TRIM/MAX/REVERSED/DZ), PWM in us."""

    channel: int = spec(doc="1-based RC channel", ge=1, le=18)
    min: int = spec(1100, ge=800, le=2200)
    trim: int = spec(1500, ge=800, le=2200)
    max: int = spec(1900, ge=800, le=2200)
    reversed: bool = False
    dead_zone: int = spec(20, ge=0, le=200)

    def validate(self, path: str) -> None:
        lo, trim, hi = self.min, self.trim, self.max
        if not lo < trim < hi:
            # the culprit: the one furthest from its default (the others agree)
            default = RcChannelConfig(channel=1)
            bad = max(
                ("min", "trim", "max"), key=lambda f: abs(getattr(self, f) - getattr(default, f))
            )
            raise ConfigError(f"{path}.{bad}: need min < trim < max, got {lo} < {trim} < {hi}")
        if trim + self.dead_zone >= hi or trim - self.dead_zone <= lo:
            raise ConfigError(
                f"{path}.dead_zone: {self.dead_zone} us does not fit the range {lo}..{trim}..{hi}"
            )


@dataclass(frozen=True)
class RcMapConfig:
    """RCMAP: which channel carries which stick (ArduCopter defaults 1-4)."""

    roll: RcChannelConfig = spec(RcChannelConfig(channel=1))
    pitch: RcChannelConfig = spec(RcChannelConfig(channel=2))
    throttle: RcChannelConfig = spec(RcChannelConfig(channel=3, dead_zone=30))
    yaw: RcChannelConfig = spec(RcChannelConfig(channel=4))

    def validate(self, path: str) -> None:
        sticks = ("roll", "pitch", "throttle", "yaw")
        for k, stick in enumerate(sticks):
            n = getattr(self, stick).channel
            for other in sticks[:k]:
                if getattr(self, other).channel == n:
                    raise ConfigError(f"{path}.{stick}.channel: channel {n} is already {other}'s")


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle: its link and the ArduCopter parameters the actuation inverts."""

    name: str
    sysid: int = spec(doc="MAVLink system id", ge=1, le=254)
    link: str = spec("udpout:127.0.0.1:14561", doc="pymavlink connection string")
    baud: int = spec(57600, gt=0, le=10_000_000)
    rc: RcMapConfig = spec(RcMapConfig())
    angle_max: float = spec(
        0.5235987755982988,
        doc="ANGLE_MAX, rad (the firmware: 10..80 deg)",
        ge=0.17453292519943295,
        le=1.3962634015954636,
    )
    hover_throttle: float = spec(0.5, doc="MOT_THST_HOVER", gt=0.1, lt=0.9)
    thrust_max: float = spec(
        32.0, doc="N, total thrust at throttle 1, full battery", gt=0.0, le=10_000.0
    )
    pilot_yaw_rate: float = spec(3.14159, doc="rad/s at full yaw stick", gt=0.0, le=20.0)


@dataclass(frozen=True)
class SystemConfig:
    """The quadrotors-bar system as the controller knows it (P&D Section III, Table X)."""

    gravity: float = spec(9.81, doc="m/s^2", ge=1.0, le=30.0)
    vehicle_masses: tuple[float, float] = spec((1.442, 1.442), doc="M_i, kg", ge=0.05, le=50.0)
    cable_lengths: tuple[float, float] = spec((1.4, 1.4), doc="l_i, m", ge=0.05, le=20.0)
    attachments: tuple[float, float] = spec(
        (1.0, -1.0), doc="d_i, m, signed along n", ge=-20.0, le=20.0
    )
    bar_length: float = spec(2.0, doc="m (drawing and inertia)", ge=0.01, le=50.0)
    bar_inertia: float = spec(
        0.11, doc="J, kg m^2, about an axis perpendicular to n", ge=1e-6, le=1000.0
    )
    attitude_gain: float = spec(6.0, doc="k_theta of (36), 1/s", ge=0.1, le=100.0)

    def validate(self, path: str) -> None:
        d1, d2 = self.attachments
        if abs(d1 - d2) < 1e-6:
            raise ConfigError(f"{path}.attachments: d_1 and d_2 must differ, got {d1}, {d2}")


@dataclass(frozen=True)
class BatteryConfig:
    """Battery drain as the simulator models it (the disturbance the integral (43) absorbs)."""

    thrust_loss_per_minute: float = spec(
        0.02, doc="fraction of thrust lost per minute", ge=0.0, lt=1.0
    )
    voltage_full: float = spec(12.6, doc="V", gt=0.0, le=100.0)
    voltage_empty: float = spec(10.5, doc="V", gt=0.0, le=100.0)
    capacity_minutes: float = spec(12.0, gt=0.0, le=1000.0)

    def validate(self, path: str) -> None:
        if self.voltage_empty >= self.voltage_full:
            raise ConfigError(
                f"{path}.voltage_empty: must be below voltage_full ({self.voltage_full} V), "
                f"got {self.voltage_empty} V"
            )


@dataclass(frozen=True)
class SimMocapConfig:
    """The simulated motion capture's imperfections."""

    latency: float = spec(0.007, doc="s, exposure to arrival", ge=0.0, le=0.5)
    position_noise: float = spec(0.0005, doc="m, std", ge=0.0, le=0.1)
    angle_noise: float = spec(0.002, doc="rad, std", ge=0.0, le=0.5)


@dataclass(frozen=True)
class UncertaintyConfig:
    """Ranges the Monte-Carlo sweep draws the truth from (uniform)."""

    bar_mass: tuple[float, float] = spec((0.25, 0.40), doc="kg", ge=0.0, le=100.0)
    cable_length_rel: float = spec(0.03, doc="relative half-width", ge=0.0, lt=0.5)
    vehicle_mass_rel: float = spec(0.05, ge=0.0, lt=0.5)
    attitude_gain: tuple[float, float] = spec((4.0, 9.0), doc="1/s", ge=0.1, le=100.0)
    thrust_loss_per_minute: tuple[float, float] = spec((0.0, 0.04), ge=0.0, lt=1.0)
    mocap_noise: tuple[float, float] = spec((0.0, 0.002), doc="m", ge=0.0, le=0.1)
    mocap_latency: tuple[float, float] = spec((0.003, 0.02), doc="s", ge=0.0, le=0.5)
    position_tolerance: float = spec(0.05, doc="m, success bound at phase ends", gt=0.0, le=10.0)
    attitude_tolerance: float = spec(
        0.0524, doc="rad, success bound at phase ends", gt=0.0, le=3.15
    )

    def validate(self, path: str) -> None:
        for name in (
            "bar_mass",
            "attitude_gain",
            "thrust_loss_per_minute",
            "mocap_noise",
            "mocap_latency",
        ):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"{path}.{name}: need low <= high, got {lo}, {hi}")


@dataclass(frozen=True)
class ElasticInitialConfig:
    """Where the elastic fast simulation starts (T Section VI's initial conditions): the load
    at rest at `position` (m) with ZYX Euler angles `euler_zyx` (rad), the robots where the
    cables carrying f̄ of T (8) for this pose and `internal_force` (N; null = the
    controller's t_L) put them (T (7)), then moved by `robot_offsets` (m, world)."""

    position: tuple[float, float, float] = spec((0.0, 0.0, 1.0), doc="m", ge=-100.0, le=100.0)
    euler_zyx: tuple[float, float, float] = spec((0.0, 0.0, 0.0), doc="rad", ge=-7.0, le=7.0)
    internal_force: float | None = spec(None, doc="N", ge=-1000.0, le=1000.0)
    robot_offsets: tuple[tuple[float, float, float], tuple[float, float, float]] = spec(
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), doc="m, world", ge=-10.0, le=10.0
    )


@dataclass(frozen=True)
class ElasticSimConfig:
    """The elastic-cable plant of T (1)-(2) (sitl/model/elastic.py) when `sim.plant` is elastic;
    null values fall back to `sim` / `system` as `sitl.model.params.elastic_params` does."""

    robot_model: Literal["double_integrator", "attitude_loop"] = spec(
        "attitude_loop",
        doc="attitude_loop: P&D (36) from the RC targets; double_integrator: the RC force "
        "acts at once (no attitude lag), the paper's position-controlled robot",
    )
    load_mass: float | None = spec(None, doc="m_L, kg (null: sim.bar_mass)", gt=0.0, le=100.0)
    load_inertia: tuple[float, float, float] | None = spec(
        None, doc="J_L diagonal, kg m^2", ge=1e-6, le=1000.0
    )
    load_damping: tuple[float, float, float] | None = spec(
        None, doc="B_L, N m s", ge=0.0, le=1000.0
    )
    attachments: tuple[tuple[float, float, float], tuple[float, float, float]] | None = spec(
        None, doc="^L b_i, m, load frame (null: system.attachments along x)", ge=-20.0, le=20.0
    )
    stiffness: tuple[float, float] | None = spec(None, doc="k_i, N/m", gt=0.0, le=1e6)
    rest_lengths: tuple[float, float] | None = spec(None, doc="l0_i, m", ge=0.05, le=20.0)
    cable_damping: tuple[float, float] = spec(
        (0.0, 0.0), doc="N s/m, only while taut", ge=0.0, le=1e4
    )
    robot_drag: float = spec(0.0, doc="N s/m", ge=0.0, le=1000.0)
    ground: bool = False
    ground_stiffness: float = spec(1.0e4, doc="N/m per contact point", gt=0.0, le=1e7)
    ground_damping: float = spec(200.0, doc="N s/m per contact point", ge=0.0, le=1e5)
    friction: float = spec(0.5, ge=0.0, le=10.0)
    friction_speed: float = spec(0.01, doc="m/s", gt=0.0, le=10.0)
    vehicle_rest_height: float = spec(0.1, doc="m", ge=0.0, le=10.0)
    load_rest_height: float = spec(0.0, doc="m", ge=0.0, le=10.0)
    initial: ElasticInitialConfig | None = spec(
        None, doc="null: at rest at the equilibrium (7)-(8) of the mission's first target"
    )


@dataclass(frozen=True)
class ReceiverConfig:
    """A safety pilot's transmitter as the simulated vehicle's RC receiver sees it: the sticks
    it holds, PWM in us (each on its RCMAP channel; other channels read 1500)."""

    roll: int = spec(1500, ge=800, le=2200)
    pitch: int = spec(1500, ge=800, le=2200)
    throttle: int = spec(1000, ge=800, le=2200)
    yaw: int = spec(1500, ge=800, le=2200)


@dataclass(frozen=True)
class SimVehicleConfig:
    """One simulated vehicle's truth (sitl/model/arducopter_params.py): the ArduCopter
    parameters its firmware has (unset = the firmware default, so an entry without them is a
    vehicle nobody set up), its RC receiver (null: none fitted) and its true thrust."""

    params: dict[str, float] = spec({}, doc="ArduCopter parameters, firmware names and units")
    receiver: ReceiverConfig | None = spec(None, doc="null: no RC receiver fitted")
    thrust_max: float | None = spec(
        None,
        doc="N at full throttle, full battery (null: vehicles[k].thrust_max)",
        gt=0.0,
        le=10_000.0,
    )
    thrust_expo: float | None = spec(
        None,
        doc="the propulsion's true thrust curve expo (null: 0.65, the one the default "
        "MOT_THST_EXPO linearises); differing from MOT_THST_EXPO bends thrust vs throttle",
        ge=-1.0,
        le=1.0,
    )

    def validate(self, path: str) -> None:
        hover = self.params.get("MOT_THST_HOVER")
        # AP_MotorsMulticopter keeps the hover throttle in [0.125, 0.6875]
        if isinstance(hover, int | float) and not 0.125 <= hover <= 0.6875:
            raise ConfigError(f"{path}.params.MOT_THST_HOVER: must be 0.125..0.6875, got {hover}")
        try:
            vehicle_params(params_with(self.params), self.thrust_max or 1.0, self.params)
        except ParamError as exc:
            raise ConfigError(f"{path}.params.{exc.name}: {exc.reason}") from None
        except ValueError as exc:
            raise ConfigError(f"{path}.params: {exc}") from None


@dataclass(frozen=True)
class SimConfig:
    """What the simulator treats as truth; unset values fall back to `system`."""

    seed: int = spec(1, ge=0, le=2**32 - 1)
    plant: Literal["rigid", "elastic"] = "rigid"
    step: float = spec(0.01, doc="s, largest integration step", ge=1e-5, le=0.02)
    bar_mass: float = spec(0.33, doc="kg, the true bar mass", ge=0.01, le=100.0)
    vehicle_masses: tuple[float, float] | None = spec(None, doc="kg", ge=0.05, le=50.0)
    cable_lengths: tuple[float, float] | None = spec(None, doc="m", ge=0.05, le=20.0)
    attitude_gain: float | None = spec(None, ge=0.1, le=100.0)
    thrust_max: tuple[float, float] | None = spec(None, doc="N", gt=0.0, le=10_000.0)
    headings: tuple[float, float] = spec(
        (0.0, 0.0), doc="held vehicle yaw, rad (world z)", ge=-7.0, le=7.0
    )
    battery: BatteryConfig = spec(BatteryConfig())
    mocap: SimMocapConfig = spec(SimMocapConfig())
    uncertainty: UncertaintyConfig = spec(UncertaintyConfig())
    cable_stiffness: float = spec(2000.0, doc="N/m, elastic plant", gt=0.0, le=1e7)
    bar_damping: tuple[float, float, float] = spec(
        (0.01, 0.01, 0.01), doc="N m s, elastic", ge=0.0, le=100.0
    )
    elastic: ElasticSimConfig = spec(ElasticSimConfig())
    vehicles: tuple[SimVehicleConfig, ...] = spec(
        (), doc="per vehicle (uav1, uav2): firmware parameters, receiver, true thrust"
    )
    field_elevation: float = spec(
        0.0, doc="m AMSL of the flying site (air density: the motors' compensation)", ge=-500.0
    )
    floor: float | None = spec(
        0.0,
        doc="m, world z of the floor the bar and vehicles rest on (null: none, P&D's plant)",
        ge=-10.0,
        le=10.0,
    )


@dataclass(frozen=True)
class QualisysConfig:
    host: str = "127.0.0.1"
    port: int = spec(22223, ge=1, le=65535)


@dataclass(frozen=True)
class UdpMocapConfig:
    bind: str = "127.0.0.1"
    port: int = spec(51001, ge=1, le=65535)
    allowed_sources: tuple[str, ...] = ("127.0.0.1",)


@dataclass(frozen=True)
class PlausibilityConfig:
    """What a tracked body can physically do (mocap/plausibility.py): a pose beyond it is a
    bad frame for that body (counted, dropped, handled as lost)."""

    max_speed: float = spec(3.0, doc="m/s, fastest any body moves", gt=0.0, le=50.0)
    max_acceleration: float = spec(
        15.0, doc="m/s^2 (ANGLE_MAX 30 deg tilts to 5.7 horizontally)", gt=0.0, le=500.0
    )
    slack: float = spec(0.05, doc="m, allowed beyond the motion bound (noise)", gt=0.0, le=1.0)
    arena_margin: float = spec(
        1.0, doc="m, the arena is the geofence grown by this", ge=0.0, le=10.0
    )
    max_capture_lead: float = spec(0.05, doc="s, capture time ahead of receipt", ge=0.0, le=1.0)
    max_capture_jump: float = spec(
        0.25, doc="s, capture clock ahead of receipt clock", gt=0.0, le=5.0
    )
    reacquire_after: float = spec(
        0.1, doc="s unseen after which a body must be confirmed again", gt=0.0, le=10.0
    )
    confirm_frames: int = spec(3, doc="consecutive consistent poses that confirm it", ge=1, le=50)


@dataclass(frozen=True)
class MocapConfig:
    """Where poses come from, and the names of the bodies in the mocap system."""

    source: Literal["sim", "qualisys", "udp", "mcap"] = "sim"
    rate: float = spec(100.0, doc="Hz, expected frame rate", ge=1.0, le=2000.0)
    bodies: dict[str, str] = spec({"bar": "bar", "uav1": "uav1", "uav2": "uav2"})
    bar_axis: Literal["x", "y", "z", "-x", "-y", "-z"] = "x"
    qualisys: QualisysConfig = spec(QualisysConfig())
    udp: UdpMocapConfig = spec(UdpMocapConfig())
    replay_log: str | None = None
    plausibility: PlausibilityConfig = spec(PlausibilityConfig())

    def validate(self, path: str) -> None:
        missing = {"bar", "uav1", "uav2"} - set(self.bodies)
        if missing:
            raise ConfigError(f"{path}.bodies: missing {sorted(missing)}")


@dataclass(frozen=True)
class WorldConfig:
    """The sections of a setup file the simulator reads (others are ignored)."""

    system: SystemConfig = spec(SystemConfig())
    vehicles: tuple[VehicleConfig, VehicleConfig] = spec(
        (
            VehicleConfig(name="uav1", sysid=1, link="udpout:127.0.0.1:14561"),
            VehicleConfig(name="uav2", sysid=2, link="udpout:127.0.0.1:14562"),
        )
    )
    sim: SimConfig = spec(SimConfig())
    mocap: MocapConfig = spec(MocapConfig())


WORLD_SECTIONS = ("system", "vehicles", "sim", "mocap")


def load_world_config(path: Path | None, overrides: Sequence[str] = ()) -> WorldConfig:
    """The world's sections of a setup file (default: the packaged paper experiment)."""
    data = load_yaml(path or default_config_path())
    data = apply_overrides(data, overrides)
    world = {k: v for k, v in data.items() if k in WORLD_SECTIONS}
    return from_mapping(WorldConfig, world)
