"""The world's config sections (``system``, ``vehicles``, ``sim``, ``mocap``): defined here
because the simulator must read them without knowing the controller; loaded and validated by
sitl/typed_config.py (a bad value names its dotted key and the reason).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sitl.model.arducopter_params import ParamError, params_with, vehicle_params
from sitl.paths import default_config_path
from sitl.typed_config import (
    ConfigError,
    apply_overrides,
    from_mapping,
    load_yaml,
    spec,
    to_plain,
)

__all__ = [
    "BatteryConfig",
    "ConfigError",
    "ElasticInitialConfig",
    "ElasticSimConfig",
    "FirmwareSimConfig",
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


_FIRMWARE_PARAMS = {
    "FRAME_CLASS": 1,  # quad
    "FRAME_TYPE": 1,  # X (ArduPilot's copter.parm flies its own plus-frame model: 0)
    "SIM_RC_FAIL": 1,  # no RC receiver fitted: no pulses (sim.vehicles[k].receiver null)
    "MOT_PWM_MIN": 1000,  # the motors' PWM range, whatever the RC calibration
    "MOT_PWM_MAX": 2000,
    "MOT_BAT_VOLT_MAX": 0,  # no voltage compensation: the JSON interface carries no battery
    "GPS1_TYPE": 0,  # no GPS indoors: LAND without a position source, as the simulated vehicle
}


@dataclass(frozen=True)
class FirmwareSimConfig:
    """The world ArduPilot's own firmware flies (``--firmware``, docs/firmware-in-the-loop.md):
    each vehicle a 6-DoF rigid body with four rotors, quad X (sitl/model/quad6dof.py), its
    mass from `sim`/`system`, its rotors' thrust from `vehicles[k].thrust_max` (or
    `sim.thrust_max`), its thrust curve from `sim.vehicles[k].thrust_expo`; and the
    ArduCopter parameters the ground station sets before a firmware flight beyond those
    `vehicles[k]` describes."""

    rate_hz: int = spec(
        800,
        doc="SIM_RATE_HZ, the physics rate: the firmware refuses to arm below 1.8 times its "
        "400 Hz loop rate ('PreArm: Gyro 0 rate 400Hz < loop ratex1.8 720Hz')",
        ge=720,
        le=2000,
    )
    diagonal: float = spec(0.35, doc="m, motor-to-motor diagonal", gt=0.05, le=5.0)
    inertia: tuple[float, float, float] | None = spec(
        None,
        doc="kg m^2, body FRD diagonal (null: half the mass on the rotor ring, "
        "m r^2 / 4, m r^2 / 4, m r^2 / 2 with r the half diagonal, as ArduPilot's SIM_Frame)",
        gt=0.0,
        le=100.0,
    )
    motor_time_constant: float = spec(0.02, doc="s, each rotor's thrust lag", gt=0.0, le=1.0)
    yaw_torque_ratio: float = spec(
        0.016, doc="m: a rotor's drag torque (N m) per newton of its thrust", ge=0.0, le=0.5
    )
    gyro_noise: float = spec(0.001, doc="rad/s, std per axis per physics step", ge=0.0, le=1.0)
    accel_noise: float = spec(0.02, doc="m/s^2, std per axis per physics step", ge=0.0, le=10.0)
    home: tuple[float, float] = spec(
        (59.35, 18.07), doc="lat, lon (deg) of the arena's origin", ge=-180.0, le=180.0
    )
    params: dict[str, float] = spec(
        _FIRMWARE_PARAMS,
        doc="ArduCopter parameters (firmware names and units) the ground station sets on the "
        "firmware before the flight, beyond what vehicles[k] describes",
    )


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
    firmware: FirmwareSimConfig = spec(FirmwareSimConfig())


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
