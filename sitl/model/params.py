"""A config's models, built in one place: the rigid plant (P&D (1)-(2)), the elastic plant
(T (1)-(2)), the vehicle model and its battery. Every run (``groundstation sim``, ``python -m
sitl``, the ground station's actuation, the analyses) gets its models here, so one config
means one system.

The functions take the world's sections of a config (`WorldSections`: `system`, `sim`,
`vehicles`), which both sitl's `WorldConfig` and the ground station's `Config` carry.
"""

from __future__ import annotations

from typing import Protocol

from sitl.config import RcChannelConfig, SimConfig, SystemConfig, VehicleConfig
from sitl.model.arducopter import ArduCopterParams, BatteryParams, RcChannelMap
from sitl.model.arducopter_vehicle import simulated_vehicle
from sitl.model.elastic import ElasticParams
from sitl.model.quad6dof import QuadParams
from sitl.model.rigid import RigidParams

__all__ = [
    "MAX_CONTACT_STEP",
    "WorldSections",
    "arducopter_params",
    "battery_params",
    "elastic_params",
    "elastic_step",
    "quad_params",
    "rigid_params",
    "vehicle_params",
]

MAX_CONTACT_STEP = 0.002  # s: RK4 with the floor's penalty contact (sitl/model/elastic.py)


class WorldSections(Protocol):
    """The sections of a config that describe the world (sitl's `WorldConfig`, the ground
    station's `Config`)."""

    @property
    def system(self) -> SystemConfig: ...

    @property
    def sim(self) -> SimConfig: ...

    @property
    def vehicles(self) -> tuple[VehicleConfig, VehicleConfig]: ...


def arducopter_params(v: VehicleConfig, thrust_max: float | None = None) -> ArduCopterParams:
    """The vehicle model of one configured vehicle (its RC map, ANGLE_MAX, MOT_THST_HOVER,
    thrust, PILOT_Y_RATE); `thrust_max` replaces the configured thrust (the simulator's truth)."""

    def ch(c: RcChannelConfig) -> RcChannelMap:
        return RcChannelMap(c.channel, c.min, c.trim, c.max, c.reversed, c.dead_zone)

    return ArduCopterParams(
        roll=ch(v.rc.roll),
        pitch=ch(v.rc.pitch),
        throttle=ch(v.rc.throttle),
        yaw=ch(v.rc.yaw),
        angle_max=v.angle_max,
        hover_throttle=v.hover_throttle,
        thrust_max=v.thrust_max if thrust_max is None else thrust_max,
        pilot_yaw_rate=v.pilot_yaw_rate,
    )


def vehicle_params(cfg: WorldSections) -> tuple[ArduCopterParams, ArduCopterParams]:
    """The simulated vehicles' truth: each vehicle's firmware model from `sim.vehicles`
    (`arducopter_vehicle.simulated_vehicle`: its parameters, thrust and air density)."""
    return simulated_vehicle(cfg, 0).model, simulated_vehicle(cfg, 1).model


def quad_params(cfg: WorldSections, index: int) -> QuadParams:
    """Vehicle `index` as the 6-DoF body the firmware flies (sitl/model/quad6dof.py): its mass
    (`sim.vehicle_masses` or `system`), `sim.firmware` (diagonal, inertia, rotor lag, yaw
    torque ratio), its true thrust and thrust curve (`simulated_vehicle`), MOT_SPIN_MIN/MAX
    (`sim.firmware.params`, else the vehicle's `sim.vehicles[k].params`), the motors' PWM range
    MOT_PWM_MIN/MAX of `sim.firmware.params` (else the throttle channel's RCn_MIN/MAX, as
    AP_MotorsMulticopter::get_pwm_output_min), the battery's drain; the landing gear a
    tilt spring of the weight on a 0.1 m lever, critically damped, resting at the elastic
    plant's vehicle rest height on its floor's stiffness."""
    fw = cfg.sim.firmware
    plant = elastic_params(cfg, ground=True)
    mass = (cfg.sim.vehicle_masses or cfg.system.vehicle_masses)[index]
    r = 0.5 * fw.diagonal
    inertia = fw.inertia or (0.25 * mass * r * r, 0.25 * mass * r * r, 0.5 * mass * r * r)
    truth = simulated_vehicle(cfg, index)
    extra = fw.params
    throttle = cfg.vehicles[index].rc.throttle
    pwm_min, pwm_max = extra.get("MOT_PWM_MIN", 0.0), extra.get("MOT_PWM_MAX", 0.0)
    if not 0.0 < pwm_min < pwm_max:
        pwm_min, pwm_max = float(throttle.min), float(throttle.max)
    stiffness = mass * cfg.system.gravity * 0.1
    return QuadParams(
        mass=mass,
        inertia=inertia,
        arm=r,
        thrust_max=truth.thrust_max,
        expo=truth.model.thrust_expo
        if truth.model.true_thrust_expo is None
        else truth.model.true_thrust_expo,
        spin_min=extra.get("MOT_SPIN_MIN", truth.params["MOT_SPIN_MIN"]),
        spin_max=extra.get("MOT_SPIN_MAX", truth.params["MOT_SPIN_MAX"]),
        pwm_min=pwm_min,
        pwm_max=pwm_max,
        tau=fw.motor_time_constant,
        yaw_ratio=fw.yaw_torque_ratio,
        loss_per_minute=cfg.sim.battery.thrust_loss_per_minute,
        gear_stiffness=stiffness,
        gear_damping=2.0 * (stiffness * min(inertia[0], inertia[1])) ** 0.5,
        rest_height=plant.vehicle_rest_height,
        ground_stiffness=plant.ground_stiffness,
    )


def battery_params(sim: SimConfig) -> BatteryParams:
    """The simulated battery (`sim.battery`)."""
    b = sim.battery
    return BatteryParams(
        b.thrust_loss_per_minute, b.voltage_full, b.voltage_empty, b.capacity_minutes
    )


def rigid_params(cfg: WorldSections) -> RigidParams:
    """The rigid plant's truth: `system` overridden by `sim` (bar mass, vehicle masses, cable
    lengths); the bar a thin rod, J = m L² / 12 with L = system.bar_length."""
    s, sim = cfg.system, cfg.sim
    return RigidParams(
        gravity=s.gravity,
        bar_mass=sim.bar_mass,
        bar_inertia=max(sim.bar_mass, 1e-6) * s.bar_length**2 / 12.0,
        vehicle_masses=sim.vehicle_masses or s.vehicle_masses,
        cable_lengths=sim.cable_lengths or s.cable_lengths,
        attachments=s.attachments,
    )


def elastic_params(cfg: WorldSections, ground: bool | None = None) -> ElasticParams:
    """The elastic plant's truth: `sim.elastic`, its nulls filled from `sim` and `system`
    (bar mass, inertia (J/1000, J, J) from system.bar_inertia, damping sim.bar_damping,
    attachments system.attachments along the load's x, stiffness sim.cable_stiffness,
    rest lengths and vehicle masses from sim or system). Vehicles are attitude-loop robots.
    `ground` replaces `sim.elastic.ground` (``python -m sitl`` starts on the floor)."""
    s, sim, e = cfg.system, cfg.sim, cfg.sim.elastic
    d1, d2 = s.attachments
    J = s.bar_inertia
    return ElasticParams(
        gravity=s.gravity,
        load_mass=e.load_mass or max(sim.bar_mass, 1e-3),
        load_inertia=e.load_inertia or (max(J * 1e-3, 1e-5), J, J),
        load_damping=e.load_damping or sim.bar_damping,
        attachments=e.attachments or ((d1, 0.0, 0.0), (d2, 0.0, 0.0)),
        stiffness=e.stiffness or (sim.cable_stiffness, sim.cable_stiffness),
        rest_lengths=e.rest_lengths or sim.cable_lengths or s.cable_lengths,
        cable_damping=e.cable_damping,
        robot_model="attitude_loop",
        robot_masses=sim.vehicle_masses or s.vehicle_masses,
        robot_drag=e.robot_drag,
        attitude_gain=sim.attitude_gain or s.attitude_gain,
        ground=e.ground if ground is None else ground,
        ground_stiffness=e.ground_stiffness,
        ground_damping=e.ground_damping,
        friction=e.friction,
        friction_speed=e.friction_speed,
        vehicle_rest_height=e.vehicle_rest_height,
        load_rest_height=e.load_rest_height,
    )


def elastic_step(sim: SimConfig, plant: ElasticParams) -> float:
    """The elastic plant's integration step: `sim.step`, at most `MAX_CONTACT_STEP` with the
    floor on."""
    return min(sim.step, MAX_CONTACT_STEP) if plant.ground else sim.step
