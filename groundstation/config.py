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
    "RecorderConfig",
    "SaturationConfig",
    "SupervisorConfig",
    "TransitionConfig",
    "load_config",
    "load_mission",
    "to_plain",
    "with_overrides",
]


@dataclass(frozen=True)
class GainsConfig:
    """Gains of (10)-(11) and (43): kp in 1/s^2, kd in 1/s (x, y, z), ki_z in 1/s^3."""

    kp: tuple[float, float, float] = spec((2.9, 2.9, 1.0), gt=0.0)
    kd: tuple[float, float, float] = spec((2.4, 2.4, 1.2), gt=0.0)
    ki_z: float = spec(0.5, ge=0.0)


@dataclass(frozen=True)
class SaturationConfig:
    """The sigmas of (10) and (43): p in m, d in m/s (x, y, z), i_z in m/s^2."""

    p: tuple[float, float, float] = spec((1.0, 1.0, 0.5), gt=0.0)
    d: tuple[float, float, float] = spec((1.0, 1.0, 0.5), gt=0.0)
    i_z: float = spec(5.0, gt=0.0)


@dataclass(frozen=True)
class TransitionConfig:
    """How the set-point moves between mission targets (minimum-jerk blends)."""

    max_speed: float = spec(0.25, doc="m/s", gt=0.0)
    max_yaw_rate: float = spec(0.3, doc="rad/s", gt=0.0)
    min_duration: float = spec(2.0, doc="s", ge=0.0)


@dataclass(frozen=True)
class AdmittanceConfig:
    """Tognon et al.'s master-slave admittance law (3) with internal force (Table I
    defaults; uav1 is the master). The law's model of the system: m_L = controller.bar_mass,
    |^L b_1| = system.attachments (d_1 = -d_2), l0_i = system.cable_lengths, m_Ri =
    system.vehicle_masses, k_i = cable_stiffness (docs/tognon.md)."""

    internal_force: float = spec(1.5, doc="t_L, N: > 0 the desired pose is stable (Theorem 3)")
    inertia: tuple[float, float] = spec((3.0, 0.5), doc="M_A per robot (times I), kg", gt=0.0)
    damping: tuple[float, float] = spec((18.0, 1.3), doc="B_A per robot, N s/m", gt=0.0)
    stiffness: tuple[float, float] = spec((15.0, 0.0), doc="K_A per robot (slave 0), N/m", ge=0.0)
    cable_stiffness: tuple[float, float] = spec((20.0, 20.0), doc="k_i (law), N/m", gt=0.0)
    transport_time: float = spec(10.0, doc="t_f of (19), s", gt=0.0)
    tracking_kp: float = spec(16.0, doc="1/s^2, attitude-loop vehicles track the filter", gt=0.0)
    tracking_kd: float = spec(8.0, doc="1/s", gt=0.0)

    def validate(self, path: str) -> None:
        if self.stiffness[1] != 0.0 or self.stiffness[0] <= 0.0:
            raise ConfigError(f"{path}.stiffness: need K_A1 > 0 (master) and K_A2 = 0 (slave)")


@dataclass(frozen=True)
class ControllerConfig:
    """The control law and what it assumes."""

    type: Literal["pid", "admittance"] = "pid"
    bar_mass: float = spec(0.0, doc="kg, the bar mass the law assumes (the paper flew 0)", ge=0.0)
    gains: GainsConfig = spec(GainsConfig())
    saturation: SaturationConfig = spec(SaturationConfig())
    integral_init_bar_mass: float | None = spec(
        0.33, doc="kg: start the integral where it holds a bar of this mass; null = 0", ge=0.0
    )
    windup_fraction: float = spec(
        0.95, doc="integral limit as a fraction of sigma_iz", gt=0.0, lt=1.0
    )
    integrand_bound: float | None = spec(
        0.5, doc="m: the integrand e3^T(p_i* - p_i) saturates here (null = as printed)", gt=0.0
    )
    transition: TransitionConfig = spec(TransitionConfig())
    admittance: AdmittanceConfig = spec(AdmittanceConfig())


@dataclass(frozen=True)
class EstimatorConfig:
    velocity_cutoff_hz: float = spec(15.0, gt=0.0)
    latency_compensation: bool = True
    max_gap: float = spec(0.5, doc="s a body may be unseen before the state is invalid", gt=0.0)


@dataclass(frozen=True)
class GcsConfig:
    sysid: int = spec(255, ge=1, le=255)
    heartbeat_rate: float = spec(1.0, doc="Hz", gt=0.0)
    signing_key_file: str | None = None


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits that make the supervisor hold or land (docs/operator.md)."""

    stale_hold: float = spec(0.1, doc="T1, s: a body older than this -> hold", gt=0.0)
    stale_land: float = spec(1.0, doc="T2, s: older than this -> both land", gt=0.0)
    heartbeat_timeout: float = spec(2.0, doc="s", gt=0.0)
    geofence_min: tuple[float, float, float] = (-3.0, -3.0, -0.1)
    geofence_max: tuple[float, float, float] = (3.0, 3.0, 3.5)
    max_tilt: float = spec(0.7, doc="rad, vehicle tilt", gt=0.0)
    max_cable_angle: float = spec(1.0, doc="rad, from vertical", gt=0.0)
    max_bar_pitch: float = spec(0.6, doc="rad", gt=0.0)
    min_battery_voltage: float = spec(10.5, doc="V", ge=0.0)
    deadline: float = spec(0.005, doc="s, tick latency budget", gt=0.0)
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


@dataclass(frozen=True)
class RecorderConfig:
    directory: str = "logs"
    chunk_size: int = spec(65536, doc="bytes per MCAP chunk", gt=0)
    flush_period: float = spec(1.0, doc="s of log time between forced flushes", gt=0.0)
    scene_rate: float = spec(20.0, doc="Hz of /scene and /tf", gt=0.0)
    truth: bool = True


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
    recorder: RecorderConfig = spec(RecorderConfig())
    sim: SimConfig = spec(SimConfig())
    mission: str = spec("missions/paper_experiment.yaml", doc="path, relative to the config file")
    source_path: str = spec("", doc="set by the loader: the file this config came from")

    def validate(self, path: str) -> None:
        names = [v.name for v in self.vehicles]
        if names != ["uav1", "uav2"]:
            raise ConfigError(f"vehicles: names must be uav1 and uav2, got {names}")
        if self.vehicles[0].sysid == self.vehicles[1].sysid:
            raise ConfigError("vehicles.1.sysid: both vehicles have the same system id")

    def mission_path(self) -> Path:
        """The mission file, resolved against the config file's folder."""
        base = Path(self.source_path).parent if self.source_path else default_config_path().parent
        candidate = Path(self.mission)
        return candidate if candidate.is_absolute() else base / candidate


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Read, override and validate a setup file (default: the paper's experiment)."""
    file = resolve_config_path(path) if path is not None else default_config_path()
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

    t: float = spec(doc="s", ge=0.0)
    position: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None
    euler_zyx: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.euler_zyx is not None and self.direction is None:
            _, pitch, yaw = self.euler_zyx
            axis = (
                math.cos(yaw) * math.cos(pitch),
                math.sin(yaw) * math.cos(pitch),
                -math.sin(pitch),
            )
            object.__setattr__(self, "direction", axis)

    def validate(self, path: str) -> None:
        if self.direction is not None:
            x, y, z = self.direction
            if (x * x + y * y + z * z) < 1e-12:
                raise ConfigError(f"{path}.direction: must be non-zero")
        if self.euler_zyx is not None:
            _, pitch, yaw = self.euler_zyx
            axis = (math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch))
            axis = (*axis, -math.sin(pitch))
            norm = math.sqrt(sum(a * a for a in self.direction))
            if any(abs(a - b / norm) > 1e-6 for a, b in zip(axis, self.direction, strict=True)):
                raise ConfigError(f"{path}: direction and euler_zyx disagree; give one of them")


@dataclass(frozen=True)
class Disturbance:
    """An impulse (N s, world frame) on a body at time t: simulation only."""

    t: float = spec(ge=0.0)
    body: Literal["bar", "uav1", "uav2"] = "bar"
    impulse: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Mission:
    """A timed list of set-points, and simulated disturbances."""

    duration: float = spec(doc="s", gt=0.0)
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
