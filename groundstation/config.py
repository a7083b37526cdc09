"""The ground station's whole config tree and the mission file.

One YAML file describes a setup (see configs/paper_experiment.yaml and the README's config
section). `load_config` reads it, applies ``--set dotted.key=value`` overrides and validates
everything; errors are one-line `ConfigError`s naming the key path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mocap.geometry import axis_zyx
from sitl.config import (
    ConfigError,
    MocapConfig,
    SimConfig,
    SystemConfig,
    VehicleConfig,
    apply_overrides,
    from_mapping,
    load_yaml,
    spec,
    to_plain,
)
from sitl.paths import default_config_path, resolve_config_path

__all__ = [
    "AdmittanceConfig",
    "Config",
    "ConfigError",
    "ControllerConfig",
    "Disturbance",
    "EstimatorConfig",
    "GainsConfig",
    "GcsConfig",
    "Mission",
    "MissionTarget",
    "PreflightConfig",
    "RecorderConfig",
    "SaturationConfig",
    "SupervisorConfig",
    "TransitionConfig",
    "check_mission_fits",
    "load_config",
    "load_mission",
    "to_plain",
    "with_overrides",
]


LIFT_MARGIN = 1.3  # thrust_max over the weight a vehicle carries at rest


@dataclass(frozen=True)
class GainsConfig:
    """Gains of (10)-(11) and (43): kp in 1/s^2, kd in 1/s (x, y, z), ki_z in 1/s^3; k_psi in
    1/s, the bar-yaw damping beyond P&D (docs/control.md; 0 = the paper's law)."""

    kp: tuple[float, float, float] = spec((2.9, 2.9, 1.0), gt=0.0, le=1000.0)
    kd: tuple[float, float, float] = spec((2.4, 2.4, 1.2), gt=0.0, le=1000.0)
    ki_z: float = spec(0.5, ge=0.0, le=1000.0)
    k_psi: float = spec(0.0, doc="1/s, bar-yaw damping (`check --suggest k_psi`)", ge=0.0, le=100.0)


@dataclass(frozen=True)
class SaturationConfig:
    """The sigmas of (10) and (43): p in m, d in m/s (x, y, z), i_z in m/s^2."""

    p: tuple[float, float, float] = spec((1.0, 1.0, 0.5), gt=0.0, le=100.0)
    d: tuple[float, float, float] = spec((1.0, 1.0, 0.5), gt=0.0, le=100.0)
    i_z: float = spec(5.0, gt=0.0, le=100.0)


@dataclass(frozen=True)
class TransitionConfig:
    """How the set-point moves between mission targets (minimum-jerk blends)."""

    max_speed: float = spec(0.25, doc="m/s", gt=0.0, le=10.0)
    max_yaw_rate: float = spec(0.3, doc="rad/s", gt=0.0, le=10.0)
    min_duration: float = spec(2.0, doc="s", ge=0.0, le=3600.0)


@dataclass(frozen=True)
class AdmittanceConfig:
    """Tognon et al.'s master-slave admittance law (3) with internal force (Table I
    defaults; uav1 is the master). The law's model of the system: m_L = controller.bar_mass,
    |^L b_1| = system.attachments (d_1 = -d_2), l0_i = system.cable_lengths, m_Ri =
    system.vehicle_masses, k_i = cable_stiffness (docs/tognon.md)."""

    internal_force: float = spec(
        1.5, doc="t_L, N: > 0 the desired pose is stable (Theorem 3)", ge=-1000.0, le=1000.0
    )
    inertia: tuple[float, float] = spec(
        (3.0, 0.5), doc="M_A per robot (times I), kg", gt=0.0, le=1000.0
    )
    damping: tuple[float, float] = spec((18.0, 1.3), doc="B_A per robot, N s/m", gt=0.0, le=1e4)
    stiffness: tuple[float, float] = spec(
        (15.0, 0.0), doc="K_A per robot (slave 0), N/m", ge=0.0, le=1e4
    )
    cable_stiffness: tuple[float, float] = spec((20.0, 20.0), doc="k_i (law), N/m", gt=0.0, le=1e6)
    transport_time: float = spec(10.0, doc="t_f of (19), s", gt=0.0, le=3600.0)
    tracking_kp: float = spec(
        16.0, doc="1/s^2, attitude-loop vehicles track the filter", gt=0.0, le=1e4
    )
    tracking_kd: float = spec(8.0, doc="1/s", gt=0.0, le=1000.0)
    start: Literal["setpoint", "rest"] = spec(
        "setpoint",
        doc="pi_A at the first tick: 'setpoint' its pi_A-bar (the paper's study); 'rest' the "
        "input that holds the vehicles where they stand, then (19) to the set-point (fly)",
    )

    def validate(self, path: str) -> None:
        if self.stiffness[1] != 0.0 or self.stiffness[0] <= 0.0:
            raise ConfigError(f"{path}.stiffness: need K_A1 > 0 (master) and K_A2 = 0 (slave)")


@dataclass(frozen=True)
class ControllerConfig:
    """The control law and what it assumes."""

    type: Literal["pid", "admittance"] = "pid"
    bar_mass: float = spec(
        0.0, doc="kg, the bar mass the law assumes (the paper flew 0)", ge=0.0, le=100.0
    )
    gains: GainsConfig = spec(GainsConfig())
    saturation: SaturationConfig = spec(SaturationConfig())
    integral_init_bar_mass: float | None = spec(
        0.33,
        doc="kg: start the integral where it holds a bar of this mass; null = 0",
        ge=0.0,
        le=100.0,
    )
    windup_fraction: float = spec(
        0.95, doc="integral limit as a fraction of sigma_iz", gt=0.0, lt=1.0
    )
    integrand_bound: float | None = spec(
        0.5,
        doc="m: the integrand e3^T(p_i* - p_i) saturates here (null = as printed)",
        gt=0.0,
        le=100.0,
    )
    transition: TransitionConfig = spec(TransitionConfig())
    admittance: AdmittanceConfig = spec(AdmittanceConfig())


@dataclass(frozen=True)
class EstimatorConfig:
    velocity_cutoff_hz: float = spec(15.0, doc="Hz", gt=0.0, le=1000.0)
    latency_compensation: bool = True
    max_gap: float = spec(
        0.5, doc="s a body may be unseen before the state is invalid", gt=0.0, le=10.0
    )


@dataclass(frozen=True)
class GcsConfig:
    sysid: int = spec(255, ge=1, le=255)
    heartbeat_rate: float = spec(1.0, doc="Hz", gt=0.0, le=50.0)
    signing_key_file: str | None = None


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits that make the supervisor hold or land (docs/operator.md)."""

    stale_hold: float = spec(0.1, doc="T1, s: a body older than this -> hold", gt=0.0, le=10.0)
    stale_land: float = spec(1.0, doc="T2, s: older than this -> both land", gt=0.0, le=60.0)
    heartbeat_timeout: float = spec(
        2.0, doc="s without a vehicle's HEARTBEAT -> it is silent: the pair reacts", gt=0.0, le=60.0
    )
    silence_timeout: float = spec(
        0.5,
        doc="s without any message from a vehicle (it sends about 12 a second) -> it is silent",
        gt=0.0,
        le=60.0,
    )
    geofence_min: tuple[float, float, float] = spec(
        (-3.0, -3.0, -0.1), doc="m", ge=-1000.0, le=1000.0
    )
    geofence_max: tuple[float, float, float] = spec((3.0, 3.0, 3.5), doc="m", ge=-1000.0, le=1000.0)
    max_tilt: float = spec(0.7, doc="rad, vehicle tilt", gt=0.0, lt=1.5708)
    max_cable_angle: float = spec(1.0, doc="rad, from vertical", gt=0.0, le=3.1416)
    max_bar_pitch: float = spec(0.6, doc="rad", gt=0.0, lt=1.5708)
    min_battery_voltage: float = spec(
        10.5,
        doc="V: pre-flight minimum, and BATT_LOW_VOLT for a vehicle that did not report it "
        "(in flight the battery failsafe is the vehicle's own: BATT_LOW_VOLT, BATT_LOW_TIMER)",
        ge=0.0,
        le=100.0,
    )
    deadline: float = spec(0.005, doc="s, tick latency budget", gt=0.0, le=1.0)
    integral_warning: float = spec(
        0.2,
        doc="pre-flight warns when the previous flight's sigma(k_iz xi) settled more than "
        "this fraction of sigma_iz from its start (the model is off: groundstation identify)",
        gt=0.0,
        le=1.0,
    )

    def validate(self, path: str) -> None:
        if self.stale_land <= self.stale_hold:
            raise ConfigError(f"{path}.stale_land: must exceed stale_hold ({self.stale_hold})")
        for axis, lo, hi in zip("xyz", self.geofence_min, self.geofence_max, strict=True):
            if not lo < hi:
                raise ConfigError(
                    f"{path}.geofence_max: empty geofence, {axis} max {hi} is not above min {lo}"
                )


@dataclass(frozen=True)
class PreflightConfig:
    """What `fly` checks of the vehicles' parameters before arming (docs/mavlink.md)."""

    params: dict[str, float] = spec(
        {},
        doc="expected ArduCopter parameters the vehicles section has no key for (both "
        "vehicles; e.g. MOT_THST_EXPO: 0.7); default: the firmware's defaults",
    )
    param_timeout: float = spec(5.0, doc="s to wait for the vehicles' parameters", gt=0.0)


@dataclass(frozen=True)
class RecorderConfig:
    directory: str = "logs"
    chunk_size: int = spec(1 << 20, doc="bytes per MCAP chunk", ge=1024, le=1 << 30)
    flush_period: float = spec(1.0, doc="s of log time between forced flushes", gt=0.0, le=3600.0)
    scene_rate: float = spec(20.0, doc="Hz of /scene and /tf", gt=0.0, le=1000.0)
    truth: bool = True
    truth_rate: float = spec(
        20.0, doc="Hz of /sim/truth/* (0: every tick; a seeded sim reruns exactly)", ge=0.0
    )
    writer: str = spec(
        "process",
        doc="where records are encoded and written: inline, thread or process",
        choices=("inline", "thread", "process"),
    )


@dataclass(frozen=True)
class Config:
    """A whole setup file."""

    system: SystemConfig = spec(SystemConfig())
    controller: ControllerConfig = spec(ControllerConfig())
    estimator: EstimatorConfig = spec(EstimatorConfig())
    vehicles: tuple[VehicleConfig, VehicleConfig] = spec(
        (
            VehicleConfig(name="uav1", sysid=1, link="udpout:127.0.0.1:14561"),
            VehicleConfig(name="uav2", sysid=2, link="udpout:127.0.0.1:14562"),
        )
    )
    gcs: GcsConfig = spec(GcsConfig())
    mocap: MocapConfig = spec(MocapConfig())
    supervisor: SupervisorConfig = spec(SupervisorConfig())
    preflight: PreflightConfig = spec(PreflightConfig())
    recorder: RecorderConfig = spec(RecorderConfig())
    sim: SimConfig = spec(SimConfig())
    mission: str = spec("missions/paper_experiment.yaml", doc="path, relative to the config file")
    source_path: str = spec("", doc="set by the loader: the file this config came from")

    def validate(self, path: str) -> None:
        for k, v in enumerate(self.vehicles):
            if v.name != f"uav{k + 1}":
                raise ConfigError(f"vehicles.{k}.name: must be uav{k + 1}, got {v.name!r}")
        if self.vehicles[0].sysid == self.vehicles[1].sysid:
            raise ConfigError("vehicles.1.sysid: both vehicles have the same system id")
        self._check_lift()
        sup, period = self.supervisor, 1.0 / self.mocap.rate
        if sup.stale_hold <= 2.0 * period:
            raise ConfigError(
                f"supervisor.stale_hold: {sup.stale_hold:g} s must exceed two frame periods "
                f"at mocap.rate {self.mocap.rate:g} Hz ({2.0 * period:g} s)"
            )
        if self.estimator.max_gap <= 2.0 * period:
            raise ConfigError(
                f"estimator.max_gap: {self.estimator.max_gap:g} s must exceed two frame "
                f"periods at mocap.rate {self.mocap.rate:g} Hz ({2.0 * period:g} s)"
            )
        full = self.sim.battery.voltage_full
        if sup.min_battery_voltage >= full:
            raise ConfigError(
                f"supervisor.min_battery_voltage: {sup.min_battery_voltage:g} V is not below "
                f"a full battery (sim.battery.voltage_full {full:g} V): pre-flight would fail"
            )

    def _check_lift(self, margin: float = LIFT_MARGIN) -> None:
        """Each vehicle lifts itself and its static share of the heaviest bar the setup
        names (law, truth, integral start), with `margin`: thrust_max >= margin (M_i + m
        |d_j| / |d_1 - d_2|) g (P&D (5) at rest), for the law's model and for the truth."""
        g = self.system.gravity
        d1, d2 = self.system.attachments
        c = self.controller
        bar = max(c.bar_mass, self.sim.bar_mass, c.integral_init_bar_mass or 0.0)
        shares = (bar * abs(d2) / abs(d1 - d2), bar * abs(d1) / abs(d1 - d2))
        sim = self.sim
        for i in range(2):
            cases = [
                (
                    f"vehicles.{i}.thrust_max",
                    self.vehicles[i].thrust_max,
                    self.system.vehicle_masses[i],
                )
            ]
            if sim.thrust_max is not None or sim.vehicle_masses is not None:
                thrust = sim.thrust_max[i] if sim.thrust_max else self.vehicles[i].thrust_max
                mass = sim.vehicle_masses[i] if sim.vehicle_masses else cases[0][2]
                key = f"sim.thrust_max.{i}" if sim.thrust_max else f"sim.vehicle_masses.{i}"
                cases.append((key, thrust, mass))
            for key, thrust, mass in cases:
                need = margin * (mass + shares[i]) * g
                if thrust < need:
                    raise ConfigError(
                        f"{key}: {self.vehicles[i].name} cannot lift itself ({mass:g} kg) and "
                        f"its share of the bar ({shares[i]:.3g} kg) with a {margin:g}x margin: "
                        f"thrust_max {thrust:g} N, need >= {need:.3g} N"
                    )

    def mission_path(self) -> Path:
        """The mission file, resolved against the config file's folder."""
        base = Path(self.source_path).parent if self.source_path else default_config_path().parent
        candidate = Path(self.mission)
        return candidate if candidate.is_absolute() else base / candidate


def check_mission_fits(config: Config, mission: Mission) -> None:
    """The mission's bar positions, and the vehicles above its attachments at the first
    target, lie inside the geofence (else the supervisor would land the flight at once)."""
    lo, hi = config.supervisor.geofence_min, config.supervisor.geofence_max
    for i, tg in enumerate(mission.targets):
        if tg.position is not None and not all(
            a <= v <= b for a, v, b in zip(lo, tg.position, hi, strict=True)
        ):
            raise ConfigError(
                f"mission.targets.{i}.position: {list(tg.position)} is outside the geofence "
                f"(supervisor.geofence_min {list(lo)}, geofence_max {list(hi)})"
            )
    first = mission.targets[0]
    assert first.position is not None and first.direction is not None
    n = first.direction
    norm = math.sqrt(sum(v * v for v in n))
    for k, (d, length) in enumerate(
        zip(config.system.attachments, config.system.cable_lengths, strict=True)
    ):
        p = [first.position[j] + d * n[j] / norm + (length if j == 2 else 0.0) for j in range(3)]
        if not all(a <= v <= b for a, v, b in zip(lo, p, hi, strict=True)):
            raise ConfigError(
                f"supervisor.geofence_max: uav{k + 1} above its attachment at the mission's "
                f"start ({', '.join(f'{v:.2f}' for v in p)}) is outside the geofence"
            )


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Read, override and validate a setup file (default: the paper's experiment)."""
    file = resolve_config_path(path) if path is not None else default_config_path()
    if not Path(file).exists():  # a path is a path: no fallback to a packaged file
        raise ConfigError(f"{file}: no such file (`groundstation configs` lists the packaged ones)")
    data = apply_overrides(load_yaml(file), overrides)
    data["source_path"] = str(Path(file).resolve())
    return from_mapping(Config, data)


def config_from_plain(data: dict) -> Config:
    """Rebuild a Config from `to_plain(config)` (what a log's /config channel carries)."""
    return from_mapping(Config, data)


def with_overrides(config: Config, overrides: Sequence[str]) -> Config:
    """`config` with `--set`-style ``key=value`` overrides applied (and validated again)."""
    return config_from_plain(apply_overrides(to_plain(config), list(overrides)))


# --- missions -------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionTarget:
    """From time t (s): bar position p* (m) and/or direction n*; None keeps it.

    The PID law needs n* horizontal (P&D Remark 1; checked by build_pipeline); the admittance
    law takes any n* = R̄_L e1. `euler_zyx` (roll, pitch, yaw, rad; R = Rz Ry Rx, T Table I)
    may give the attitude instead: it sets `direction` to R e1 (roll is not controllable).
    """

    t: float = spec(doc="s", ge=0.0, le=86400.0)
    position: tuple[float, float, float] | None = spec(None, doc="m", ge=-1000.0, le=1000.0)
    direction: tuple[float, float, float] | None = spec(None, ge=-1000.0, le=1000.0)
    euler_zyx: tuple[float, float, float] | None = spec(None, doc="rad", ge=-7.0, le=7.0)

    def __post_init__(self) -> None:
        if self.euler_zyx is not None and self.direction is None:
            _, pitch, yaw = self.euler_zyx
            object.__setattr__(self, "direction", axis_zyx(pitch, yaw))

    def validate(self, path: str) -> None:
        if self.direction is not None:
            x, y, z = self.direction
            if (x * x + y * y + z * z) < 1e-12:
                raise ConfigError(f"{path}.direction: must be non-zero")
        if self.euler_zyx is not None:
            _, pitch, yaw = self.euler_zyx
            axis = axis_zyx(pitch, yaw)
            direction = self.direction or axis  # __post_init__ set it from euler_zyx
            norm = math.sqrt(sum(a * a for a in direction))
            if any(abs(a - b / norm) > 1e-6 for a, b in zip(axis, direction, strict=True)):
                raise ConfigError(f"{path}: direction and euler_zyx disagree; give one of them")


@dataclass(frozen=True)
class Disturbance:
    """An impulse (N s, world frame) on a body at time t: simulation only."""

    t: float = spec(doc="s", ge=0.0, le=86400.0)
    body: Literal["bar", "uav1", "uav2"] = "bar"
    impulse: tuple[float, float, float] = spec((0.0, 0.0, 0.0), doc="N s", ge=-100.0, le=100.0)


@dataclass(frozen=True)
class Mission:
    """A timed list of set-points, and simulated disturbances."""

    duration: float = spec(doc="s", gt=0.0, le=86400.0)
    targets: tuple[MissionTarget, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()

    def validate(self, path: str) -> None:
        where = f"{path}.targets" if path else "targets"
        if not self.targets:
            raise ConfigError(f"{where}: at least one target is needed")
        first = self.targets[0]
        if first.position is None or first.direction is None:
            raise ConfigError(f"{where}.0: the first target needs a position and a direction")
        times = [tg.t for tg in self.targets]
        if times != sorted(times):
            raise ConfigError(f"{where}: times must not decrease")


def load_mission(path: str | Path, overrides: Sequence[str] = ()) -> Mission:
    """Read and validate a mission file."""
    data = apply_overrides(load_yaml(resolve_config_path(path)), overrides)
    return from_mapping(Mission, data)
